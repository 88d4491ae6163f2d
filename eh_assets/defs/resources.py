"""Resources: where the captures are read from, where the products are written, and the body
model mesh fitting uses.

The two paths take a path that may be relative (resolved against the project root, see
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
from eh_core.storage import StoragePath, is_url, storage_location

DATA_ROOT_ENV = "EH_DATA_ROOT"
STORAGE_ROOT_ENV = "EH_STORAGE_ROOT"
DEFAULT_DATA_ROOT = "data_samples"
DEFAULT_STORAGE_ROOT = ".dagster/storage"
ANNY_CACHE_ENV = "ANNY_CACHE_DIR"
DEFAULT_ANNY_CACHE_DIR = "~/.cache/anny"  # the anny wheel's own default
BODY_MODELS = ("anny", "smpl")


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
    """Where the product IO manager writes: ``<root>/<asset key>/<clip>.parquet``. ``root`` is a
    path (local or shared) or a URL such as ``s3://bucket/prefix`` (eh_core.storage)."""

    root: str = DEFAULT_STORAGE_ROOT

    def is_url(self) -> bool:
        return is_url(_value(self.root))

    def location(self) -> StoragePath:
        """The storage root for products: an absolute ``Path``, or a ``UPath`` for a URL."""
        value = _value(self.root)
        return storage_location(value) if is_url(value) else resolve_path(value)

    def resolved(self) -> Path:
        """The storage root as an absolute path (relative paths: from the project root), for the
        stages that write folders of files (exports, checkpoints). ValueError for a URL root."""
        value = _value(self.root)
        if is_url(value):
            raise ValueError(f"storage root {value}: this stage writes files on a filesystem; an object-store "
                             "root holds the Parquet products only (docs/scaling.md, Storage)")
        return resolve_path(value)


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


class BodyModelResource(dg.ConfigurableResource):
    """The body model the ``meshes`` asset fits (and ``eh export mesh`` rebuilds vertices with).

    Anny's first construction on a machine builds a cache of about a minute or more under
    ``anny_cache_dir``; keep that folder between runs (CI: between the steps of one run) so later
    constructions take seconds. SMPL's files are licensed: point ``smpl_model_path`` at your own.
    """

    model: str = "anny"
    anny_cache_dir: str = DEFAULT_ANNY_CACHE_DIR
    smpl_model_path: str = ""
    smpl_gender: str = "neutral"
    device: str = "auto"

    def torch_device(self) -> str:
        """``device`` resolved: "auto" is CUDA when torch sees a GPU, else CPU."""
        import torch

        value = _value(self.device)
        return ("cuda" if torch.cuda.is_available() else "cpu") if value == "auto" else value

    def build(self, model: str | None = None):
        """A BodyModel (``eh_core.body``): ``model`` (default: this resource's), on ``torch_device()``.
        Raises ValueError for an unknown model name, FileNotFoundError for a missing SMPL file."""
        name = _value(model or self.model)
        if name not in BODY_MODELS:
            raise ValueError(f"unknown body model {name!r}; choose one of {', '.join(BODY_MODELS)}")
        if name == "anny":
            from eh_core.body.anny_model import AnnyBody

            return AnnyBody(device=self.torch_device(), cache_dir=str(resolve_path(_value(self.anny_cache_dir))))
        from eh_core.body.smpl_model import SMPLBody

        path = _value(self.smpl_model_path)
        if not path:
            raise FileNotFoundError("body model 'smpl' needs smpl_model_path (your own SMPL .pkl or its folder)")
        return SMPLBody(resolve_path(path), gender=_value(self.smpl_gender), device=self.torch_device())


def body_model_resource(model: str = "anny", anny_cache_dir: str | os.PathLike[str] | None = None,
                        smpl_model_path: str = "") -> BodyModelResource:
    """The body model resource: Anny by default, its cache at ``anny_cache_dir`` if given, else
    ``$ANNY_CACHE_DIR``, else ``~/.cache/anny``."""
    cache = str(anny_cache_dir) if anny_cache_dir is not None else _env_or(ANNY_CACHE_ENV, DEFAULT_ANNY_CACHE_DIR)
    return BodyModelResource(model=model, anny_cache_dir=cache, smpl_model_path=smpl_model_path)
