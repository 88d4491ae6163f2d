"""poses_2d -> poses_3d -> poses_3d_refined materialized by Dagster on both sample clips (camera
poses: the gt oracle written through the IO manager), their checks, metadata and stored
products, the ground-truth evaluation, and the triangulation input rules."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import dagster as dg
import numpy as np
import pytest

from eh_assets.defs.assets._clip_asset import PRODUCT_IO_MANAGER_KEY
from eh_assets.defs.assets.boxes_2d import boxes_2d
from eh_assets.defs.assets.cylinders import cylinders
from eh_assets.defs.assets.manifest import clip_manifest
from eh_assets.defs.assets.poses_2d import poses_2d
from eh_assets.defs.assets.poses_3d import poses_3d
from eh_assets.defs.assets.poses_3d_refined import poses_3d_refined
from eh_assets.definitions import build_resources
from eh_assets.defs.io_manager import read_product, write_product
from eh_assets.defs.partitions import CLIPS, clips_partitions
from eh_core.camera_poses import camera_poses_from_ground_truth
from eh_core.capture import discover_captures
from eh_core.capture.layout import read_manifest
from eh_core.evaluation.poses import evaluate_poses_3d, evaluate_poses_3d_refined
from eh_core.poses import (Poses2D, Poses3D, Poses3DRefined, TriangulationSettings, refine_poses, refinement_statistics,
                            triangulate_poses)

DATA = Path(__file__).resolve().parents[2] / "data_samples"


@pytest.fixture(scope="module")
def materialized(tmp_path_factory):
    storage = tmp_path_factory.mktemp("storage")
    keys = discover_captures(DATA)
    source = dg.AssetSpec("camera_poses", partitions_def=clips_partitions).with_io_manager_key(PRODUCT_IO_MANAGER_KEY)
    results = {}
    with dg.instance_for_test() as instance:
        instance.add_dynamic_partitions(CLIPS, list(keys))
        for key, folder in keys.items():
            write_product(camera_poses_from_ground_truth(folder), storage / "camera_poses" / f"{key}.parquet")
            results[key] = (Path(folder), dg.materialize(
                [clip_manifest, source, cylinders, boxes_2d, poses_2d, poses_3d, poses_3d_refined],
                instance=instance, partition_key=key, raise_on_error=False,
                resources=build_resources(data_root=DATA, storage_root=storage)))
    return storage, results


def test_both_sample_clips_materialize_and_refinement_lowers_mpjpe(materialized):
    storage, results = materialized
    assert len(results) == 2
    for key, (folder, result) in results.items():
        assert result.success, key
        p2 = read_product(storage / "poses_2d" / f"{key}.parquet")
        p3 = read_product(storage / "poses_3d" / f"{key}.parquet")
        pr = read_product(storage / "poses_3d_refined" / f"{key}.parquet")
        assert isinstance(p2, Poses2D) and isinstance(p3, Poses3D) and isinstance(pr, Poses3DRefined)
        assert p2.kept.mean() > 0.9 and p3.valid.mean() > 0.9  # simulated estimator, gt cameras
        assert p3.views == read_manifest(folder).exo_cameras  # exo only by default
        checks = {e.asset_check_key.name: e for e in result.get_asset_check_evaluations()}
        for name in ("kept_fraction", "inlier_ratio", "reprojection_error", "limb_length_cov", "change_vs_poses_3d"):
            assert checks[name].passed, (key, name, checks[name].metadata)
        before = evaluate_poses_3d(p3, folder)["mpjpe_m"]
        after = evaluate_poses_3d_refined(pr, folder)["mpjpe_refined_m"]
        # measured 4.3 -> 3.1 cm (tagging) and 3.9 -> 2.4 cm (fencing); the bounds leave room for
        # other seeds of RANSAC without letting a broken stage through
        assert 0.005 < before < 0.08 and after < before, (key, before, after)
        meta_refined = result.asset_materializations_for_node("poses_3d_refined")[0].metadata
        for name, value in refinement_statistics(p3, pr).items():  # the asset reports eh_core's figures
            assert meta_refined[name].value == pytest.approx(value), name
        # the asset maps into gt's world by a similarity fitted to gt camera poses: identity to ~1e-9 m
        assert meta_refined["gt_mpjpe_refined_m"].value == pytest.approx(after, abs=1e-6)
        meta3 = result.asset_materializations_for_node("poses_3d")[0].metadata
        assert meta3["gt_mpjpe_m"].value == pytest.approx(before)
        meta2 = result.asset_materializations_for_node("poses_2d")[0].metadata
        assert "data:image/png;base64," in meta2["thumbnail"].value


def test_dropped_person_views_and_unconfident_joints_do_not_reach_triangulation(materialized):
    storage, results = materialized
    key, (folder, _) = sorted(results.items())[0]
    p2 = read_product(storage / "poses_2d" / f"{key}.parquet")
    manifest = read_manifest(folder)
    cam = manifest.exo_cameras[0]
    kept = p2.kept & (p2.view != cam)  # drop every person-view of one camera
    confident = p2.confident.copy()
    confident[:, 0] = False  # and every nose
    p3 = triangulate_poses(dataclasses.replace(p2, kept=kept, confident=confident),
                           camera_poses_from_ground_truth(folder), manifest)
    c = p3.views.index(cam)
    assert not p3.observed[:, :, c].any() and not p3.inliers[:, :, c].any()
    assert not p3.valid[:, 0].any() and np.isnan(p3.joints[:, 0]).all()
    assert p3.valid[:, 5:].mean() > 0.9  # the other cameras still triangulate the body


def test_noise_aware_defaults_beat_the_official_pixel_triangulation(materialized):
    """The defaults (residuals in expected errors, the sigma gate, left/right swaps fixed, a
    precision-weighted refinement) against the official settings on the same 2D poses and gt
    cameras. Measured refined MPJPE: fencing_s02 2.29 -> 2.01 cm, tagging_s01 2.88 -> 2.65 cm."""
    storage, results = materialized
    for key, (folder, _) in results.items():
        p2 = read_product(storage / "poses_2d" / f"{key}.parquet")
        p3 = read_product(storage / "poses_3d" / f"{key}.parquet")
        pr = read_product(storage / "poses_3d_refined" / f"{key}.parquet")
        manifest = read_manifest(folder)
        official = TriangulationSettings(weigh_by_box_scale=False, fix_left_right_swaps=False)
        p3_official = triangulate_poses(p2, camera_poses_from_ground_truth(folder), manifest, official)
        pr_official = refine_poses(p3_official, fps=manifest.fps, weigh_by_uncertainty=False)
        # The simulated estimator swaps 2 % of its person-views; the pass finds most of them.
        assert 0.005 * p2.kept.sum() < p3.left_right_swaps < 0.04 * p2.kept.sum(), (key, p3.left_right_swaps)
        assert np.isfinite(p3.uncertainty_m[p3.valid]).all() and np.isnan(p3.uncertainty_m[~p3.valid]).all()
        before, after = (evaluate_poses_3d(p, folder)["mpjpe_m"] for p in (p3_official, p3))
        assert after < 0.97 * before, (key, before, after)
        before, after = (evaluate_poses_3d_refined(p, folder)["mpjpe_refined_m"] for p in (pr_official, pr))
        assert after < 0.95 * before, (key, before, after)
