"""Products of a clip against its ground truth (``eh eval annotation``).

Each evaluator takes one product and the capture folder (``gt/``) and returns flat
``{key: float}``; :func:`evaluate_annotation` runs every evaluator whose product is given.
Loading the products from storage is the caller's (the CLI reads them through the IO manager),
so this package stays free of Dagster.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from eh_core.evaluation import poses
from eh_core.evaluation.boxes import evaluate_boxes
from eh_core.evaluation.camera_poses import evaluate_camera_poses, world_to_ground_truth
from eh_core.evaluation.keypoints2d import evaluate_poses_2d
from eh_core.evaluation.meshes import evaluate_meshes
from eh_core.evaluation.release import evaluate_against_release

# Evaluators of products in camera_poses' world: they take the world -> gt similarity too.
WORLD_EVALUATORS = {**poses.EVALUATORS, "meshes": evaluate_meshes}


def evaluators() -> dict[str, Callable[[Any, Path], dict[str, float]]]:
    """Asset key -> evaluator of that asset's product, in pipeline order."""
    return {"camera_poses": evaluate_camera_poses, "boxes_2d": evaluate_boxes, "poses_2d": evaluate_poses_2d,
            **WORLD_EVALUATORS}


def product_classes() -> dict[str, type]:
    """Asset key -> the Product class its file holds (for the default reader)."""
    from eh_core.boxes import Boxes2D
    from eh_core.camera_poses import CameraPoses
    from eh_core.meshes import Meshes
    from eh_core.poses import Poses2D

    return {"camera_poses": CameraPoses, "boxes_2d": Boxes2D, "poses_2d": Poses2D, **poses.product_classes(),
            "meshes": Meshes}


def evaluate_products(capture_dir: Path, products: Mapping[str, Any]) -> dict[str, float]:
    """Run every evaluator whose asset's product is in ``products`` (asset key -> product);
    one flat dict of all their keys. Raises CaptureFormatError when ``gt/`` is missing."""
    from eh_core.capture.errors import CaptureFormatError

    gt_dir = Path(capture_dir) / "gt"
    if not gt_dir.is_dir():
        raise CaptureFormatError(gt_dir, "no ground truth folder: only synthetic clips can be evaluated")
    # 3D products live in camera_poses' world: compare them through the rig alignment to gt.
    world_to_gt = (world_to_ground_truth(products["camera_poses"], Path(capture_dir))
                   if "camera_poses" in products else None)
    result: dict[str, float] = {}
    for key, evaluate in evaluators().items():
        if key not in products:
            continue
        if key in WORLD_EVALUATORS:
            result.update(evaluate(products[key], Path(capture_dir), world_to_gt))
        else:
            result.update(evaluate(products[key], Path(capture_dir)))
    return result


AGAINST = ("gt", "release")


def evaluate_annotation(capture_dir: Path, storage_root: Path, clip: str,
                        reader: Callable[[Path], Any] | None = None, against: str = "gt") -> dict[str, float]:
    """Evaluate whichever products of ``clip`` exist under ``storage_root``
    (``<root>/<asset key>/<clip>.parquet``, the product IO manager's layout).

    ``reader`` reads one product file; the CLI passes the IO manager's ``read_product``. The
    default reads it with ``eh_core.capture.groundtruth.read_product_file`` and the asset's
    known class (no Dagster needed). ``against``: ``"gt"`` (the clip's ``gt/``) or
    ``"release"`` (its ``processed_data``: the stored ``release_annotations`` product, else the
    folder itself; ``eh_core.evaluation.release``), with the same keys.
    """
    if against not in AGAINST:
        raise ValueError(f"against must be one of {AGAINST}, got {against!r}")
    from eh_core.capture.groundtruth import read_product_file

    classes = product_classes()
    products: dict[str, Any] = {}
    for key in evaluators():
        path = Path(storage_root) / key / f"{clip}.parquet"
        if path.is_file():
            products[key] = reader(path) if reader is not None else read_product_file(path, classes[key])
    if against == "release":
        return evaluate_against_release(products, release_annotations(capture_dir, storage_root, clip, reader))
    return evaluate_products(Path(capture_dir), products)


def release_annotations(capture_dir: Path, storage_root: Path, clip: str, reader: Callable[[Path], Any] | None = None):
    """The clip's ``release_annotations`` product from storage, else read from its
    ``processed_data``; CaptureFormatError when the capture has none."""
    from eh_core.capture import read_manifest
    from eh_core.capture.errors import CaptureFormatError
    from eh_core.capture.groundtruth import read_product_file
    from eh_core.release_annotations import PROCESSED_DIR, ReleaseAnnotations, read_release_annotations

    path = Path(storage_root) / "release_annotations" / f"{clip}.parquet"
    if path.is_file():
        return reader(path) if reader is not None else read_product_file(path, ReleaseAnnotations)
    annotations = read_release_annotations(capture_dir, read_manifest(Path(capture_dir), clip=clip))
    if annotations is None:
        raise CaptureFormatError(Path(capture_dir) / PROCESSED_DIR, "no release annotations (processed_data/bboxes, "
                                 "poses2d, poses3d, refine_poses3d, fit_poses3d, smpl)")
    return annotations
