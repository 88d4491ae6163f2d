"""Resources: where the captures are read from and where the products are written.

Both take a path that may be relative (resolved against the project root, see
:mod:`eh_assets.paths`) and both can be overridden from the environment without touching code:
``EH_DATA_ROOT`` and ``EH_STORAGE_ROOT``. When the variable is set, the resource is configured
with ``dg.EnvVar`` so the UI shows where the value came from; otherwise the default applies.
"""

from __future__ import annotations

import os
from pathlib import Path

import dagster as dg

from eh_assets.paths import resolve_path
from eh_core.capture import CaptureFormatError, discover_captures

DATA_ROOT_ENV = "EH_DATA_ROOT"
STORAGE_ROOT_ENV = "EH_STORAGE_ROOT"
DEFAULT_DATA_ROOT = "data_samples"
DEFAULT_STORAGE_ROOT = ".dagster/storage"


class DataRootResource(dg.ConfigurableResource):
    """The folder that holds the capture folders (one per clip, see docs/capture-format.md)."""

    path: str = DEFAULT_DATA_ROOT

    def resolved(self) -> Path:
        """The data root as an absolute path (relative paths: from the project root)."""
        return resolve_path(_value(self.path))

    def captures(self) -> dict[str, Path]:
        """Partition key (slug) -> capture folder, for every capture under the data root."""
        return discover_captures(self.resolved())  # CaptureFormatError: root missing or empty

    def capture_dir(self, clip: str) -> Path:
        """The capture folder of partition ``clip``; a clear error when it is not on disk."""
        captures = self.captures()
        if clip not in captures:
            known = ", ".join(sorted(captures)) or "none"
            raise CaptureFormatError(
                self.resolved(), f"no capture folder for clip {clip!r} (found: {known})"
            )
        return captures[clip]


class StorageResource(dg.ConfigurableResource):
    """The folder the product IO manager writes under: ``<root>/<asset key>/<clip>.parquet``."""

    root: str = DEFAULT_STORAGE_ROOT

    def resolved(self) -> Path:
        """The storage root as an absolute path (relative paths: from the project root)."""
        return resolve_path(_value(self.root))


def _value(field: str) -> str:
    # Inside a run Dagster has already replaced an EnvVar by its value; outside (the CLI, a
    # notebook) the resource still holds the EnvVar itself.
    return field.get_value() if isinstance(field, dg.EnvVar) else field


def _env_or(name: str, default: str) -> str | dg.EnvVar:
    return dg.EnvVar(name) if os.environ.get(name) else default


def data_root_resource(path: str | os.PathLike[str] | None = None) -> DataRootResource:
    """The data root: ``path`` if given, else ``$EH_DATA_ROOT``, else ``data_samples``."""
    return DataRootResource(path=str(path) if path is not None else _env_or(DATA_ROOT_ENV, DEFAULT_DATA_ROOT))


def storage_resource(root: str | os.PathLike[str] | None = None) -> StorageResource:
    """The storage root: ``root`` if given, else ``$EH_STORAGE_ROOT``, else ``.dagster/storage``."""
    return StorageResource(root=str(root) if root is not None else _env_or(STORAGE_ROOT_ENV, DEFAULT_STORAGE_ROOT))
