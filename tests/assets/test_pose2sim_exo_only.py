"""The Pose2Sim single-person demo (real video, four Qualisys-calibrated cameras) imported as an
exo-only capture and annotated by Dagster with the shipped BlazePose on its real pixels:
camera_poses takes the known calibration, cylinders come from the detector alone, then
boxes_2d, poses_2d, poses_3d, poses_3d_refined and meshes run. The first FRAMES frames keep it
short. Thresholds are the figures measured on these frames (`benchmarks/pose2sim_demo.py
--frames 10`, docs/models.md) with a margin; each measured value is in a comment."""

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

FRAMES = 10  # meshes fits tracks of at least 10 valid frames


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
    # in the middle of the camera ring: measured x -1.39..-1.31, y -0.015..-0.009 m
    assert np.abs(cyl.center_bottom[:, :2] - [-1.35, -0.01]).max() < 0.15
    assert np.all((cyl.height > 1.55) & (cyl.height < 1.75))  # box top (head top + margin): 1.646-1.657 m
    boxes = _product(storage, key, "boxes_2d")
    assert boxes.matched.mean() >= 0.95  # every view sees the person: 1.0


def test_real_keypoints_triangulate_consistently(annotated):
    key, storage, _ = annotated
    p3 = _product(storage, key, "poses_3d")
    valid = p3.valid
    assert valid.mean() >= 0.9  # 1.0
    assert np.median(p3.reprojection_error_px[valid]) < 8.0  # 5.4 px
    assert inlier_ratio(p3) >= 0.6  # 0.72
    ankles = p3.joints[:, 15:17][valid[:, 15:17]]
    assert np.all((ankles[:, 2] > 0.0) & (ankles[:, 2] < 0.3))  # 0.12-0.20 m: the Qualisys floor is z = 0, metres
    raw = np.where(valid[..., None], p3.joints, np.nan)
    cov = np.concatenate(list(limb_cov_per_person(raw, p3.person, p3.frame).values()))
    assert np.nanmedian(cov) < 0.05  # bone lengths steady over the frames: 0.027
    refined = _product(storage, key, "poses_3d_refined")
    cov = np.concatenate(list(limb_cov_per_person(refined.joints, refined.person, refined.frame).values()))
    assert np.nanmedian(cov) < 0.005  # the refinement's limb term: 0.0003


def test_a_body_mesh_is_fitted_to_the_real_person(annotated):
    key, storage, _ = annotated
    mesh = _product(storage, key, "meshes")
    assert mesh.num_rows == FRAMES and mesh.valid.all()
    assert np.nanmedian(mesh.joint_error_m) < 0.03  # 0.017 m
