"""``release_annotations``: the EgoHumans release's own products (``processed_data``), read as
they are published, where a sequence has them (optional: no output for other clips)."""

# No `from __future__ import annotations`: Dagster reads the context / resource annotations at runtime.

import dagster as dg

from eh_assets.defs.assets._clip_asset import clip_asset
from eh_core.capture import ClipManifest
from eh_core.release_annotations import KINDS, read_release_annotations


@clip_asset(code_version="1", kinds={"numpy"}, output_required=False)
def release_annotations(context: dg.AssetExecutionContext, clip_manifest: ClipManifest):
    """The release's boxes, 2D poses, 3D poses (triangulated, refined, fitted) and body-model
    joints of the clip's views and frames (``eh_core.release_annotations``), for ``eh eval
    annotation --against release``. Materialized only where the capture has processed_data."""
    annotations = read_release_annotations(clip_manifest.root, clip_manifest)
    if annotations is None:
        context.log.info("no processed_data in %s: nothing to read", clip_manifest.root)
        return
    yield dg.Output(annotations, metadata={
        "rows": annotations.num_rows, "anchor": annotations.anchor,
        **{f"{k}_rows": int(annotations.counts[k]) for k in KINDS},
        **{f"{k}_files": int(annotations.files[k]) for k in KINDS},
    })
