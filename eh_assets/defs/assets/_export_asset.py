"""``export_asset``: the decorator of the ``exports`` group (issue 20; ``docs/exports.md``).

An export asset writes its files under ``<storage root>/exports/<clip>/<name>`` through one
eh_core writer (atomic) and returns the writer's :class:`~eh_core.exports.ExportFiles` record,
stored as Parquet by the product IO manager like every other product. Same partitions, owners
and IO manager as the annotation assets; group ``exports``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any

import dagster as dg

from eh_assets.defs.assets._clip_asset import OWNERS, PRODUCT_IO_MANAGER_KEY
from eh_assets.progress import timed
from eh_assets.defs.checks import Bar, bar_check
from eh_assets.defs.metadata import markdown_table
from eh_assets.defs.partitions import clips_partitions
from eh_core.exports import ExportFiles

EXPORTS_GROUP = "exports"
EXPORTS_FOLDER = "exports"
CHECK_FILES = "files_written"


def export_asset(*, code_version: str, kinds: Iterable[str] = (), **asset_kwargs: Any
                 ) -> Callable[[Callable[..., Any]], dg.AssetsDefinition]:
    """``dg.asset`` for a per-clip export, with its ``files_written`` check (the asset yields
    :func:`export_results`); extra keyword arguments go to ``dg.asset``."""
    def decorate(fn: Callable[..., Any]) -> dg.AssetsDefinition:
        check = dg.AssetCheckSpec(CHECK_FILES, asset=fn.__name__,
                                  description="the export wrote at least one file and no empty one")
        return dg.asset(partitions_def=clips_partitions, group_name=EXPORTS_GROUP, owners=OWNERS,
                        io_manager_key=PRODUCT_IO_MANAGER_KEY, code_version=code_version,
                        kinds={"python", *kinds}, check_specs=[check], **asset_kwargs)(timed(fn))
    return decorate


def export_results(files: ExportFiles, metadata: dict[str, object] | None = None) -> Iterator[Any]:
    """What an export asset yields: its output (``export_metadata`` unless ``metadata``) and the
    ``files_written`` check. An empty file in an export is a writer that produced nothing (every
    format here has a header, a table or an array), so it WARNs with the count."""
    yield dg.Output(files, metadata=export_metadata(files) if metadata is None else metadata)
    empty = int((files.bytes == 0).sum())
    yield bar_check(CHECK_FILES, Bar("files", files.num_rows, ">=", 1), Bar("empty_files", empty, "<=", 0),
                    severity=dg.AssetCheckSeverity.WARN, metadata={"export_bytes": int(files.bytes.sum())})


def export_dir(storage_root: Path, clip: str, name: str) -> Path:
    """Where an export of ``clip`` lives: ``<storage>/exports/<clip>/<name>``."""
    return Path(storage_root) / EXPORTS_FOLDER / clip / name


def export_metadata(files: ExportFiles, max_rows: int = 12) -> dict[str, object]:
    """UI metadata of an export: where it is, how much, its summary figures, a file table."""
    meta: dict[str, object] = {"export_root": dg.MetadataValue.path(files.root), "files": int(files.num_rows),
                               "export_bytes": int(files.bytes.sum())}
    for key, value in files.summary.items():
        if isinstance(value, (int, float, str)) and not isinstance(value, bool):
            meta[key] = value
    shown = [(p, int(b)) for p, b in zip(files.path[:max_rows], files.bytes[:max_rows])]
    if files.num_rows > max_rows:
        shown.append((f"... {files.num_rows - max_rows} more", ""))
    meta["file_table"] = markdown_table(["file", "bytes"], shown)
    return meta
