"""Where Dagster keeps the stdout/stderr of every step (compute logs): a folder of their own.

Dagster's default, ``$DAGSTER_HOME/storage``, is the folder our default storage root
(``.dagster/storage``) also names, so run-id folders of logs sat beside the product folders.
:class:`ProjectComputeLogManager` is Dagster's ``LocalComputeLogManager`` with ``base_dir``
optional, defaulting to ``<instance folder>/compute_logs`` (``$DAGSTER_HOME``, else
``<project root>/.dagster``, the same folder a plain ``dagster dev`` from the repo root would
not otherwise know). A cluster sets ``base_dir`` to a folder every process can read (a shared
path; dagster-postgres.yaml reads it from ``$EH_COMPUTE_LOG_DIR``). docs/scaling.md, Storage.
"""

from __future__ import annotations

from dagster import Field, Float, StringSource
from dagster._core.storage.local_compute_log_manager import LocalComputeLogManager

from eh_assets.paths import default_dagster_home

COMPUTE_LOG_FOLDER = "compute_logs"


def default_compute_log_dir() -> str:
    return str(default_dagster_home() / COMPUTE_LOG_FOLDER)


class ProjectComputeLogManager(LocalComputeLogManager):
    """``LocalComputeLogManager`` whose ``base_dir`` defaults to ``<instance>/compute_logs``."""

    def __init__(self, base_dir: str | None = None, polling_timeout: float | None = None, inst_data=None):
        super().__init__(base_dir or default_compute_log_dir(), polling_timeout=polling_timeout, inst_data=inst_data)

    @classmethod
    def config_type(cls):
        return {"base_dir": Field(StringSource, is_required=False), "polling_timeout": Field(Float, is_required=False)}

    @classmethod
    def from_config_value(cls, inst_data, config_value):
        return cls(inst_data=inst_data, **config_value)
