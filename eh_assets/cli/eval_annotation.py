"""``eh eval annotation CLIP_DIR --json``: a clip's annotation products against its gt/.

:func:`annotation` is registered on the ``eh eval`` sub-app in ``evaluate.py``."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Annotated

import typer


def annotation(
    clip_dir: Annotated[Path, typer.Argument(help="The capture folder (with gt/).")],
    json_output: bool = typer.Option(False, "--json", help="Print one JSON object."),
    storage_root: Annotated[
        Path | None, typer.Option(help="Where products are. Default: $EH_STORAGE_ROOT, else .dagster/storage.")
    ] = None,
    clip: Annotated[str | None, typer.Option(help="Partition key. Default: metadata.json's clip, else the folder name.")] = None,
    against: Annotated[str, typer.Option(help="gt: the clip's gt/; release: the release's own annotations "
                                         "(processed_data), same keys, no gt/ needed.")] = "gt",
) -> None:
    """Compare the clip's stored products (camera_poses, boxes_2d, ...) with its gt/ or with the
    release's own annotations (--against release)."""
    from eh_assets.defs.io_manager import read_product
    from eh_assets.paths import resolve_cli_path
    from eh_assets.defs.resources import storage_resource
    from eh_core.capture import CaptureFormatError, read_manifest
    from eh_core.evaluation import AGAINST, evaluate_annotation

    if against not in AGAINST:
        typer.echo(f"error: --against must be one of {', '.join(AGAINST)}, got {against!r}", err=True)
        raise typer.Exit(2)
    try:
        key = clip or read_manifest(clip_dir).clip
        root = resolve_cli_path(storage_root) if storage_root is not None else storage_resource().resolved()
        result = evaluate_annotation(Path(clip_dir), root, key, reader=read_product, against=against)
    except (CaptureFormatError, FileNotFoundError) as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
    if not result:
        typer.echo(f"error: no evaluable product of clip {key!r} under {root}", err=True)
        raise typer.Exit(1)
    if json_output:
        typer.echo(json.dumps({k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in result.items()}))
    else:
        for k, v in result.items():
            typer.echo(f"{k:40s} {v:.6g}")
