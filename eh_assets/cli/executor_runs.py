"""``eh annotate --executor multiprocess|dask``: one run of the code location's asset job (the
reconstructable ``eh_assets.definitions``, which every step process or Dask worker loads itself)
through ``dg.execute_job``, with this command's data and storage roots in the run config's
resources, so a worker on another machine writes where this command says, whatever its own
environment holds.

``in_process`` stays ``dg.materialize`` (annotate_runner.py): the same run in this process.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path

import dagster as dg
from dagster._core.definitions.reconstruct import ReconstructableJob, ReconstructableRepository

from eh_assets.defs.executors import execution_config
from eh_assets.defs.resources import storage_resource
from eh_assets.paths import project_root

CODE_LOCATION_MODULE = "eh_assets.definitions"
ASSET_JOB = "__ASSET_JOB"  # Dagster's implicit job over every asset: the executor of `defs` runs it


def code_location_job() -> ReconstructableJob:
    """The implicit asset job of ``eh_assets.definitions``, as a pointer other processes reload."""
    repo = ReconstructableRepository.for_module(CODE_LOCATION_MODULE, "defs", working_directory=str(project_root()))
    return ReconstructableJob(repo, ASSET_JOB)


def roots_run_config(data_root: Path | None, storage_root: str | None) -> dict:
    """Resource config that fixes the data root and the storage root for every step of a run."""
    resources: dict = {}
    if data_root is not None:
        resources["data_root"] = {"config": {"path": str(data_root)}}
    if storage_root is not None:
        # the product IO manager's storage is the same resource (eh_assets.definitions.build_resources)
        resources["storage"] = {"config": {"root": str(storage_root)}}
    return {"resources": resources} if resources else {}


@contextmanager
def execute_out_of_process(
    instance: dg.DagsterInstance, keys: Sequence[dg.AssetKey], partition_key: str | None, run_config: Mapping,
    tags: Mapping[str, str], executor: str, scheduler: str | None,
    data_root: Path | None, storage_root: str | None,
):
    """Run ``keys`` (one ``partition_key`` or unpartitioned) with ``executor``; yields the
    ``JobExecutionResult`` (read it inside the ``with``)."""
    if storage_root is None:  # this command's default, made explicit for workers elsewhere
        storage_root = str(storage_resource().location())
    config = {**run_config, **execution_config(executor, scheduler), **roots_run_config(data_root, storage_root)}
    run_tags = {**tags, **({"dagster/partition": partition_key} if partition_key is not None else {})}
    with dg.execute_job(code_location_job(), instance, run_config=config, tags=run_tags,
                        asset_selection=list(keys), raise_on_error=False) as result:
        yield result
