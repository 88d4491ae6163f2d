"""The Dagster code location: ``dagster dev`` from the repo root finds ``defs`` here through
``[tool.dagster] module_name`` in pyproject.toml."""

from __future__ import annotations

import os

import dagster as dg

import eh_assets.defs.assets
from eh_assets.defs.assets._clip_asset import PRODUCT_IO_MANAGER_KEY
from eh_assets.defs.automation import automation_sensor, with_upstream_automation
from eh_assets.defs.executors import eh_executor
from eh_assets.defs.io_manager import ProductIOManager
from eh_assets.defs.resources import StorageResource, body_model_resource, data_root_resource, storage_resource
from eh_assets.defs.schedules import reannotate_schedule
from eh_assets.defs.sensors import annotate_clip_job, clip_folder_sensor

# Downstream assets re-materialize when their upstream does (eh_assets/defs/automation.py).
ASSETS = with_upstream_automation(dg.load_assets_from_package_module(eh_assets.defs.assets))
ASSET_CHECKS = dg.load_asset_checks_from_package_module(eh_assets.defs.assets)


def build_resources(
    data_root: str | os.PathLike[str] | None = None, storage_root: str | os.PathLike[str] | None = None,
    launch_configurable: bool = False,
) -> dict[str, object]:
    """The resources every asset may ask for; ``None`` means the env var, else the default.

    ``launch_configurable``: the storage root becomes run config (``resources: storage: config:
    root:``, default as above) that sets the IO manager's storage too, as the code location needs
    for runs whose steps run elsewhere (``eh annotate --executor dask``, the launchpad); a plain
    nested resource would keep its definition-time value in the IO manager whatever the run says.
    """
    storage = storage_resource(storage_root)
    if launch_configurable:
        storage = StorageResource.configure_at_launch(root=storage.root)
    return {
        "data_root": data_root_resource(data_root),
        PRODUCT_IO_MANAGER_KEY: ProductIOManager(storage=storage),
        "body_model": body_model_resource(),
        # the exports group writes its files under <storage>/exports/ (eh_assets/defs/assets/_export_asset.py)
        "storage": storage,
    }


defs = dg.Definitions(
    assets=ASSETS,
    asset_checks=ASSET_CHECKS,
    jobs=[annotate_clip_job],
    sensors=[clip_folder_sensor, automation_sensor],
    schedules=[reannotate_schedule],
    resources=build_resources(launch_configurable=True),
    # in_process | multiprocess (default) | dask, per run: launchpad `execution: config:` (docs/scaling.md)
    executor=eh_executor,
)
