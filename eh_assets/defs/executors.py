"""Where a run's steps execute: one executor on every job of the code location, whose run config
picks ``in_process``, ``multiprocess`` (Dagster's own) or ``dask`` (``dagster-dask``'s, unchanged).

Launchpad / run config::

    execution:
      config:
        dask:
          cluster:
            existing: {address: "tcp://10.0.0.5:8786"}   # or local: {...}, slurm: {...}, kube: {...}

``in_process`` runs every step in the run worker, ``multiprocess`` one process per step on the
run worker's machine (Dagster's default, kept as the default here), ``dask`` submits each step as
one Dask task to a scheduler: an existing one (``existing.address``) or a cluster class with its
keyword arguments (``local``, ``slurm``, ``pbs``, ``sge``, ``kube``, ... as ``dagster-dask`` takes
them). docs/scaling.md has the set-ups.

Step resources on Dask: an asset's op tag ``dagster-dask/resource_requirements`` (JSON) becomes
the Dask task's ``resources=``; :data:`GPU_RESOURCES` maps the ``gpu`` pool to ``GPU=1``, so such
a step waits for a worker started with ``--resources GPU=1``.

Retries: Dagster's ``RetryPolicy`` (:data:`HEAVY_RETRY`) applies under ``in_process`` and
``multiprocess``. ``dagster-dask`` runs with Dagster's step retries off; there a step whose worker
dies is re-run by the Dask scheduler on another worker (``distributed.scheduler.allowed-failures``,
3 by default), and its product, written atomically, is never half there.
"""

from __future__ import annotations

import json

import dagster as dg
from dagster._core.definitions.executor_definition import (
    IN_PROC_CONFIG,
    MULTI_PROC_CONFIG,
    _core_in_process_executor_creation,
    _core_multiprocess_executor_creation,
)
from dagster_dask import dask_executor
from dagster_dask.executor import DASK_RESOURCE_REQUIREMENTS_KEY, DaskExecutor

EXECUTORS = ("in_process", "multiprocess", "dask")
DEFAULT_EXECUTOR = "multiprocess"  # what a run launched from the UI or a backfill got before this setting
GPU_RESOURCES = {DASK_RESOURCE_REQUIREMENTS_KEY: json.dumps({"GPU": 1})}
"""Op tags of a ``gpu``-pool asset: on Dask it needs a worker with ``--resources GPU=1``."""
HEAVY_RETRY = dg.RetryPolicy(max_retries=1, delay=2.0)
"""Heavy stages (SfM, detection, 2D pose, mesh fit, training): one more try after a failure, e.g. a
step process killed for memory (in_process / multiprocess; Dask re-runs a lost task itself)."""


# dagster-dask's cluster types: the class each one builds (the module is imported when used).
_CLUSTERS = {
    "local": "dask.distributed:LocalCluster", "ssh": "dask.distributed:SSHCluster", "yarn": "dask_yarn:YarnCluster",
    "pbs": "dask_jobqueue:PBSCluster", "moab": "dask_jobqueue:MoabCluster", "sge": "dask_jobqueue:SGECluster",
    "lsf": "dask_jobqueue:LSFCluster", "slurm": "dask_jobqueue:SLURMCluster", "oar": "dask_jobqueue:OARCluster",
    "kube": "dask_kubernetes:KubeCluster",
}


class _Opaque:
    """Arguments Dask must pass through untouched: dask>=2024.12 walks tuples in a task's arguments
    looking for futures, and Dagster's ``@record`` types (NamedTuples that refuse iteration) break
    that walk inside ``dagster-dask`` 0.29.27's ``client.submit``."""

    def __init__(self, *args: object) -> None:
        self.args = args


def _run_step(dependencies: list, packed: _Opaque) -> list:
    """One Dagster step on a Dask worker (``dagster-dask``'s own function); ``dependencies``: the
    upstream steps' futures, which only order the tasks."""
    from dagster_dask.executor import query_on_dask_worker

    return query_on_dask_worker(dependencies, *packed.args)


class EhDaskExecutor(DaskExecutor):
    """``dagster-dask``'s executor with two fixes: the step arguments reach the worker untouched
    (:class:`_Opaque`), and each Dask task key holds the run id (``<job>.<run id>.<step>``): with
    ``<job>.<step>`` alone, two runs of one job at once (a backfill, 2 clips at a time) would share
    keys, and Dask would hand the second run the first one's task."""

    def execute(self, plan_context, execution_plan):
        import importlib

        import dask.distributed
        from dagster._core.errors import raise_execution_interrupts
        from dagster._utils import iterate_with_context
        from dagster_dask.executor import get_dask_resource_requirements

        if not plan_context.instance.is_persistent:
            raise dg.DagsterInvariantViolationError("Dask execution requires a persistent DagsterInstance")
        job_name, run = plan_context.job_name, plan_context.dagster_run
        if self.cluster_type == "existing":
            cluster = self.cluster_configuration["address"]
        elif self.cluster_type in _CLUSTERS:
            module, _, name = _CLUSTERS[self.cluster_type].partition(":")
            cluster = getattr(importlib.import_module(module), name)(**self.build_dict(job_name))
        else:
            raise ValueError(f"unknown Dask cluster type {self.cluster_type!r}; one of existing, {', '.join(_CLUSTERS)}")
        with dask.distributed.Client(cluster) as client:
            _check_resources(client, execution_plan, get_dask_resource_requirements)
            futures: dict[str, object] = {}
            for level in execution_plan.get_steps_to_execute_by_level():
                for step in level:
                    deps = [futures[k] for step_input in step.step_inputs for k in step_input.dependency_keys]
                    packed = _Opaque(plan_context.reconstructable_job, run, plan_context.run_config, [step.key],
                                     plan_context.instance.get_ref(), execution_plan.known_state)
                    futures[step.key] = client.submit(
                        _run_step, deps, packed, key=f"{job_name}.{run.run_id}.{step.key}",
                        resources=get_dask_resource_requirements(step.tags), pure=False,
                    )
            done = dask.distributed.as_completed(list(futures.values()), with_results=True)
            for _future, events in iterate_with_context(raise_execution_interrupts, done):
                yield from events


def _check_resources(client, execution_plan, requirements_of) -> None:
    """Fail now, naming the step, when workers are up and none has the Dask resources a step asks
    for (e.g. ``GPU=1``): Dask would keep such a task waiting forever. With no worker yet (an
    adaptive cluster still scaling up) nothing is checked."""
    have = [w.get("resources", {}) for w in client.scheduler_info()["workers"].values()]
    if not have:
        return
    for step in (s for level in execution_plan.get_steps_to_execute_by_level() for s in level):
        need = requirements_of(step.tags)
        if need and not any(all(r.get(k, 0) >= v for k, v in need.items()) for r in have):
            wanted = " ".join(f"{k}={v}" for k, v in need.items())
            raise dg.DagsterInvariantViolationError(
                f"step {step.key} asks for Dask worker resources {wanted}; no worker of {client.scheduler.address} "
                f"has them: start one with `dask worker {client.scheduler.address} --resources {wanted}` "
                "(docs/scaling.md, GPU pool)")


def _requirements(config: dict) -> list:
    return dg.multiple_process_executor_requirements() if set(config) & {"multiprocess", "dask"} else []


@dg.executor(
    name="eh_executor",
    config_schema=dg.Field(
        dg.Selector({"in_process": IN_PROC_CONFIG, "multiprocess": MULTI_PROC_CONFIG,
                     "dask": dask_executor.config_schema.as_field()}),
        default_value={DEFAULT_EXECUTOR: {}},
        description="Where steps run: in_process, multiprocess (one machine) or dask (a Dask cluster).",
    ),
    requirements=_requirements,
)
def eh_executor(init_context: dg.InitExecutorContext) -> dg.Executor:
    """in_process | multiprocess | dask, chosen by the run config (see the module docstring)."""
    ((kind, config),) = init_context.executor_config.items()
    if kind == "in_process":
        return _core_in_process_executor_creation(config)
    if kind == "multiprocess":
        return _core_multiprocess_executor_creation(config)
    ((cluster_type, cluster_config),) = config["cluster"].items()
    return EhDaskExecutor(cluster_type, cluster_config)


def execution_config(executor: str, scheduler: str | None = None, max_concurrent: int | None = None) -> dict:
    """The ``execution`` entry of a run config for ``executor``; ``scheduler``: a Dask scheduler
    address (``tcp://HOST:PORT``), else a local Dask cluster on this machine. Raises ValueError
    for an unknown executor or a scheduler given to another executor."""
    if executor not in EXECUTORS:
        raise ValueError(f"unknown executor {executor!r}; choose one of {', '.join(EXECUTORS)}")
    if scheduler and executor != "dask":
        raise ValueError(f"--scheduler {scheduler} is for --executor dask, not {executor}")
    if executor == "dask":
        cluster = {"existing": {"address": scheduler}} if scheduler else {"local": {}}
        return {"execution": {"config": {"dask": {"cluster": cluster}}}}
    inner: dict = {}
    if executor == "multiprocess" and max_concurrent:
        inner["max_concurrent"] = max_concurrent
    return {"execution": {"config": {executor: inner}}}
