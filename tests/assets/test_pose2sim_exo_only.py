"""The Pose2Sim single-person demo (real video, four Qualisys-calibrated cameras) imported as an
exo-only capture and annotated by Dagster with the shipped BlazePose on its real pixels:
camera_poses takes the known calibration, cylinders come from the detector alone, then
boxes_2d, poses_2d, poses_3d, poses_3d_refined and meshes run. The first FRAMES frames keep it
short. Thresholds are the figures measured on these frames (docs/models.md) with a margin."""

from __future__ import annotations

from pathlib import Path

import dagster as dg
import numpy as np
import pytest

from eh_assets.definitions import build_resources
from eh_assets.defs.assets.boxes_2d import boxes_2d
from eh_assets.defs.assets.camera_poses import camera_poses
from eh_assets.defs.assets.cylinders import cylinders
from eh_assets.defs.assets.manifest import clip_manifest
from eh_assets.defs.assets.meshes import meshes
from eh_assets.defs.assets.poses_2d import poses_2d
from eh_assets.defs.assets.poses_3d import poses_3d
from eh_assets.defs.assets.poses_3d_refined import poses_3d_refined
from eh_assets.defs.io_manager import read_product
from eh_assets.defs.partitions import CLIPS
from eh_core.capture import discover_captures
from eh_core.capture.pose2sim import import_pose2sim
from eh_core.model_files import install_models
from eh_core.poses import inlier_ratio, limb_cov_per_person

FRAMES = 6


@pytest.fixture(scope="module")
def annotated(realdata, tmp_path_factory):
    demo = realdata / "pose2sim" / "Demo_SinglePerson"
    if not demo.is_dir():
        pytest.skip(f"{demo} not present")
    install_models()
    root = tmp_path_factory.mktemp("data")
    import_pose2sim(demo, root / "demo_single", max_frames=FRAMES)
    storage = tmp_path_factory.mktemp("storage")
    (key, _), = discover_captures(root).items()
    with dg.instance_for_test() as instance:
        instance.add_dynamic_partitions(CLIPS, [key])
        result = dg.materialize(
            [clip_manifest, camera_poses, cylinders, boxes_2d, poses_2d, poses_3d, poses_3d_refined, meshes],
            instance=instance, partition_key=key, raise_on_error=False,
            resources=build_resources(data_root=root, storage_root=storage))
    return key, storage, result


def _product(storage: Path, key: str, asset: str):
    return read_product(storage / asset / f"{key}.parquet")


def test_every_asset_materializes_on_the_exo_only_capture(annotated):
    key, storage, result = annotated
    assert result.success, [str(e.step_failure_data.error) for e in result.get_step_failure_events()]
    meta = {e.asset_key.to_user_string(): e.step_materialization_data.materialization.metadata
            for e in result.get_asset_materialization_events()}
    assert meta["camera_poses"]["source"].value == "known_calibration"
    assert meta["camera_poses"]["calibration"].value.startswith("given")
    assert meta["cylinders"]["from"].value.startswith("detector blazepose:")
    for asset in ("poses_3d_refined", "meshes"):
        assert (storage / asset / f"{key}.parquet").is_file()


def test_the_detector_finds_the_one_person_at_every_frame(annotated):
    key, storage, _ = annotated
    cyl = _product(storage, key, "cylinders")
    assert sorted(set(cyl.person.tolist())) == [0] and sorted(cyl.frame.tolist()) == list(range(1, FRAMES + 1))
    # standing in the middle of the camera ring, box top (head top + margin) 1.6-1.7 m (measured 1.65)
    assert np.all(np.abs(cyl.center_bottom[:, :2] - [-1.37, -0.01]).max(axis=1) < 0.25)
    assert np.all((cyl.height > 1.5) & (cyl.height < 1.85))
    boxes = _product(storage, key, "boxes_2d")
    assert boxes.matched.mean() >= 0.95  # every view sees the person; measured 1.0


def test_real_keypoints_triangulate_consistently(annotated):
    key, storage, _ = annotated
    p3 = _product(storage, key, "poses_3d")
    valid = p3.valid
    errors = p3.reprojection_error_px[valid]
    # measured on these frames: valid 1.00, median reprojection 6.7 px, inlier ratio 0.77
    assert valid.mean() >= 0.9
    assert np.median(errors) < 12.0
    assert inlier_ratio(p3) >= 0.6
    ankles = p3.joints[:, 15:17][valid[:, 15:17]]
    assert np.all((ankles[:, 2] > -0.1) & (ankles[:, 2] < 0.35))  # the Qualisys floor is z = 0, metres
    refined = _product(storage, key, "poses_3d_refined")
    cov = np.concatenate(list(limb_cov_per_person(refined.joints, refined.person, refined.frame).values()))
    assert np.nanmedian(cov) < 0.05  # bone lengths steady over the frames (measured 0.01)
