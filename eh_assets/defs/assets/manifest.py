"""``clip_manifest``: what a capture folder holds (paper sec. 3, Data collection)."""

# No `from __future__ import annotations`: Dagster reads the context / resource annotations at runtime.

import dagster as dg
from pydantic import Field

from eh_assets.defs.assets._clip_asset import clip_asset
from eh_assets.defs.metadata import markdown_table
from eh_assets.defs.resources import DataRootResource
from eh_core.capture import ClipManifest, read_manifest

ASSET = "clip_manifest"
CHECK_IMAGES = "images_valid"
_MAX_LISTED = 50  # bad files named in the check's description (all of them are in its metadata)


class ClipManifestConfig(dg.Config):
    """What ``clip_manifest`` does with a bad frame image (empty, truncated, not a JPEG/PNG, or of
    another size than the rest of its view)."""

    on_bad_image: str = Field("drop", description="drop: the frame is left out of every view (counted in "
                              "frames_dropped, each file named by the images_valid check, WARN); fail: the "
                              "asset fails naming the files (this project, issue 21)")
    sequence_config: str | None = Field(None, description="an official-style sequence YAML (INVALID_ARIAS, "
                                        "INVALID_EXOS, CALIBRATION.MANUAL_*, ANCHOR_EGO_CAMERA; "
                                        "docs/capture-format.md); default: the *.yaml in the sequence folder")


@clip_asset(code_version="2", kinds={"json"},
            check_specs=[dg.AssetCheckSpec(CHECK_IMAGES, asset=ASSET, description="every frame image whole and "
                                           "of its view's size (WARN: names each bad file; its frame is dropped)")])
def clip_manifest(context: dg.AssetExecutionContext, config: ClipManifestConfig, data_root: DataRootResource):
    """The cameras of one clip (exo cameras; Aria devices with their rgb/left/right streams),
    their image sizes and image counts, the frame indices and timestamps shared by every view,
    the wearer of each Aria device, the scene and the train/test split.
    Read from the capture folder under the data root (docs/capture-format.md); every image is
    checked cheaply (header, size, end marker) and a frame with a bad image is dropped."""
    manifest = read_manifest(data_root.capture_dir(context.partition_key), clip=context.partition_key,
                             on_bad_image=config.on_bad_image, sequence_config=config.sequence_config)
    yield dg.Output(manifest, metadata=manifest_metadata(manifest))
    bad = manifest.bad_images
    listed = "\n".join(f"{path}: {problem}" for path, problem in list(bad.items())[:_MAX_LISTED])
    yield dg.AssetCheckResult(
        check_name=CHECK_IMAGES, asset_key=ASSET, passed=not bad, severity=dg.AssetCheckSeverity.WARN,
        description=(f"{len(bad)} bad image(s), their frames dropped:\n{listed}" if bad
                     else "every image whole and of its view's size"),
        metadata={"bad_images": len(bad), "frames_dropped": _frames_dropped(manifest),
                  "files": dg.MetadataValue.json(bad)},
    )


def _frames_dropped(m: ClipManifest) -> int:
    kept = set(m.frames)
    return len({int(p.rsplit("/", 1)[-1].split(".")[0]) for p in m.bad_images} - kept)


def manifest_metadata(m: ClipManifest) -> dict[str, object]:
    """Counts and a per-view table of a manifest, for the UI and the ``eh annotate`` summary."""
    duration = (m.timestamps_s[-1] - m.timestamps_s[0]) if len(m.timestamps_s) > 1 else 0.0
    rows = [
        (v, k, s or "-", f"{w}x{h}", n, d)
        for v, k, s, w, h, n, d in zip(
            m.view, m.kind, m.stream, m.width, m.height, m.num_images, m.image_dir
        )
    ]
    return {
        "views": len(m.view),
        "exo_cameras": len(m.exo_cameras),
        "ego_devices": len(m.ego_devices),
        "frames": len(m.frames),
        "frames_dropped": _frames_dropped(m),
        "fps": float(m.fps),
        "duration_s": float(duration),
        "scene": m.scene or "-",
        "split": m.split,
        "wearers": dg.MetadataValue.json({str(k): int(v) for k, v in m.wearers.items()}),
        "has_colmap": bool(m.has_colmap),
        "has_gt": bool(m.has_gt),
        "aria_orientation": m.aria_orientation,
        "excluded": dg.MetadataValue.json({"arias": list(m.sequence_config.get("invalid_arias", [])),
                                           "exos": list(m.sequence_config.get("invalid_exos", []))}),
        "extra_images": dg.MetadataValue.json({str(k): int(v) for k, v in m.extra_images.items()}),
        "capture": dg.MetadataValue.path(m.root),
        "view_table": markdown_table(("view", "kind", "stream", "size", "images", "folder"), rows),
    }
