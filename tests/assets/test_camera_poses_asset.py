"""camera_poses materialized by Dagster (with clip_manifest) over a real partition of a small
synthetic clip that carries a solved colmap/workplace (so no SfM runs here: the SfM path is
timed by benchmarks/camera_poses.py)."""

from __future__ import annotations

import shutil
from types import SimpleNamespace

import dagster as dg
import numpy as np
import pytest

from eh_assets.defs.assets.camera_poses import camera_poses, device_scale_check, wearer_faces_check
from eh_assets.defs.assets.manifest import clip_manifest
from eh_assets.definitions import build_resources
from eh_assets.defs.io_manager import read_product
from eh_assets.defs.partitions import CLIPS
from eh_core.camera_poses import CameraPoses
from synthetic_clips import S_RANDOM, synthetic_clip_dir, workplace_from_gt

KEY = "tagging-clip"


@pytest.fixture(scope="module")
def clip():
    return synthetic_clip_dir()


def _materialize(data_root, storage, run_config=None):
    with dg.instance_for_test() as instance:
        instance.add_dynamic_partitions(CLIPS, [KEY])
        result = dg.materialize(
            [clip_manifest, camera_poses], instance=instance, partition_key=KEY, raise_on_error=False,
            resources=build_resources(data_root=data_root, storage_root=storage), run_config=run_config)
        checks = {e.check_name: e for e in result.get_asset_check_evaluations()
                  if e.asset_key == dg.AssetKey("camera_poses")}  # not clip_manifest's images_valid
    return result, checks


@pytest.fixture
def data_root(clip, tmp_path):  # noqa: F811
    target = tmp_path / "data" / "tagging" / "clip"
    shutil.copytree(clip, target, ignore=shutil.ignore_patterns("colmap"))
    return tmp_path / "data", target


def test_materialize_stores_poses_and_passes_checks(data_root, tmp_path):
    root, capture = data_root
    workplace_from_gt(capture, capture / "colmap" / "workplace", S_RANDOM)
    result, checks = _materialize(root, tmp_path / "storage")
    assert result.success
    stored = read_product(tmp_path / "storage" / "camera_poses" / f"{KEY}.parquet")
    assert isinstance(stored, CameraPoses) and stored.source == "colmap_workplace"
    assert stored.ground_normal == [0.0, 0.0, 1.0]
    assert set(checks) == {"exo_reprojection_error", "exo_cameras_registered", "devices_aligned",
                           "head_heights_plausible", "device_scales_metric", "wearer_faces_agree",
                           "accuracy_against_gt", "alignment_files_agree"}
    assert "not measured" in checks["alignment_files_agree"].metadata["result"].value  # no .pkl files
    faces = checks["wearer_faces_agree"].metadata  # poses from gt: the faces at the noise level (1.18)
    assert faces["face_observations"].value > 100 and faces["face_error_median_sigmas"].value < 1.35, faces
    assert all(c.passed for c in checks.values()), {k: c.description for k, c in checks.items()}
    accuracy = checks["accuracy_against_gt"].metadata
    assert accuracy["camera_position_error_m_median"].value <= 0.02  # the acceptance bar
    assert accuracy["ego_position_error_m_max"].value <= 0.03
    meta = result.asset_materializations_for_node("camera_poses")[0].metadata
    assert meta["exo_registered"].value == meta["exo_cameras"].value
    assert meta["source"].value == "colmap_workplace" and "aria01" in meta["device_table"].value


def test_missing_exo_camera_fails_the_check_or_the_run(data_root, tmp_path):
    root, capture = data_root
    workplace_from_gt(capture, capture / "colmap" / "workplace", S_RANDOM, drop=("cam03",))
    result, _ = _materialize(root, tmp_path / "storage")
    assert not result.success  # default require_all_exo: the run fails naming the camera
    text = result.get_step_failure_events()[0].step_failure_data.error.to_string()
    assert "SfmError" in text and "cam03" in text
    assert not (tmp_path / "storage" / "camera_poses").exists()
    config = {"ops": {"camera_poses": {"config": {"require_all_exo": False}}}}
    result, checks = _materialize(root, tmp_path / "storage2", config)
    assert result.success
    check = checks["exo_cameras_registered"]
    assert not check.passed and check.severity == dg.AssetCheckSeverity.ERROR and "cam03" in check.description


def _report(scales, radius=5.0, **ba):
    return SimpleNamespace(device_scale=scales, rig_radius_m=radius, bundle_adjustment=ba)


def test_device_scale_check_warns_on_disagreeing_vio_scales():
    """The gt-free sign of a wrong basin: fencing_s02's bad basin had aria02 at 1.0047 (2.4 cm over
    a 5 m rig, WARN); after the floor rounds 1.0016 (0.8 cm, passes)."""
    bad = device_scale_check(_report({"aria01": 1.0, "aria02": 1.0047, "aria03": 0.9981}, ring_rounds=4,
                                     ring_converged=False, ring_last_motion_deg=0.1, ring_last_motion_m=0.03), 0.02)
    assert not bad.passed and bad.severity == dg.AssetCheckSeverity.WARN
    assert bad.metadata["device_scale_inconsistency_m"].value == pytest.approx(0.0235)
    assert "FAILS" in bad.metadata["result"].value and "aria02" in bad.description
    assert bad.metadata["floor_rounds"].value == 4 and bad.metadata["floor_converged"].value is False
    good = device_scale_check(_report({"aria01": 1.0, "aria02": 1.0016, "aria03": 0.9989}), 0.02)
    assert good.passed and good.metadata["device_scale_inconsistency_m"].value == pytest.approx(0.008)
    assert not device_scale_check(_report({"aria01": 1.0, "aria02": 1.001}, radius=float("nan")), 0.02).passed


def test_wearer_faces_check_warns_naming_the_camera_and_is_not_measured_without_keypoints():
    """fencing_s02's default solve: cam04 (10 cm off) reads 3.17 expected errors: WARN naming it;
    no keypoints in the capture: not measured (passes, says so)."""
    figures = {"face_error_median_sigmas": 1.83, "face_observations": 5248,
               "face_error_median_sigmas_cam01": 1.60, "face_error_median_sigmas_cam04": 3.17}
    bad = wearer_faces_check(SimpleNamespace(face_agreement=figures), 1.5)
    assert not bad.passed and bad.severity == dg.AssetCheckSeverity.WARN
    assert bad.metadata["face_error_median_sigmas_worst"].value == pytest.approx(3.17)
    assert "cam04" in bad.description and "FAILS" in bad.metadata["result"].value
    good = wearer_faces_check(SimpleNamespace(face_agreement={**figures, "face_error_median_sigmas_cam04": 1.2,
                                                              "face_error_median_sigmas_cam01": 1.3}), 1.5)
    assert good.passed
    none = wearer_faces_check(SimpleNamespace(face_agreement={}), 1.5)
    assert none.passed and "not measured" in none.metadata["result"].value
