"""``clip_asset``: the decorator every per-clip annotation asset uses, so a new stage is one
module of a few lines (see ``manifest.py``):

    @clip_asset(code_version="1", kinds={"pycolmap"})
    def camera_poses(context: dg.AssetExecutionContext, clip_manifest: ClipManifest) -> CameraPoses:
        \"\"\"Exo SfM + Aria VIO in one world (paper sec. 3, Camera calibration).\"\"\"
        poses = eh_core.calibration.solve(clip_manifest, ...)
        context.add_output_metadata({"reprojection_error_px": poses.rmse})
        return poses

It fixes what every annotation asset shares: the ``clips`` partitions, the ``annotation``
group, the owners, the product IO manager (Parquet), a ``code_version`` (required, so the UI
can tell which products are stale after a change in the stage's code), and the start / end lines
and stage progress of ``eh_assets.progress``.

Asset modules must not use ``from __future__ import annotations``: Dagster inspects the
annotations of ``context`` and of resource parameters at definition time.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Any

import dagster as dg

from eh_assets.defs.partitions import clips_partitions
from eh_assets.progress import timed

ANNOTATION_GROUP = "annotation"
OWNERS = ["team:egohumans"]
PRODUCT_IO_MANAGER_KEY = "product_io_manager"


def clip_asset(
    *, code_version: str, kinds: Iterable[str] = (), **asset_kwargs: Any
) -> Callable[[Callable[..., Any]], dg.AssetsDefinition]:
    """``dg.asset`` for a per-clip product; extra keyword arguments go to ``dg.asset`` unchanged.

    The asset's description is its docstring; ``kinds`` adds to ``{"python", "parquet"}`` (at
    most 10 in all, Dagster's limit).
    """
    decorate = dg.asset(
        partitions_def=clips_partitions,
        group_name=ANNOTATION_GROUP,
        owners=OWNERS,
        io_manager_key=PRODUCT_IO_MANAGER_KEY,
        code_version=code_version,
        kinds={"python", "parquet", *kinds},
        **asset_kwargs,
    )
    # Start / end lines with elapsed time and the long stages' progress (eh_assets.progress).
    return lambda fn: decorate(timed(fn))

