"""The Meshes product, fit_meshes on a sample clip's gt joints, vertices rebuilt on demand, and the
mesh evaluation keys against the clip's gt Anny bodies."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from eh_assets.defs.io_manager import read_product, write_product
from eh_core.evaluation import evaluate_products, evaluators, product_classes
from eh_core.evaluation.meshes import evaluate_meshes, gt_vertices
from eh_core.mesh_fitting import FitSettings
from eh_core.meshes import Meshes, fit_meshes, mesh_vertices, meshes_from_ground_truth
from eh_core.products import ProductSchemaError

from annotation_products import refined_from_gt

CLIP = Path(__file__).resolve().parents[2] / "data_samples" / "tagging_s01"
FPS = 20.0  # the sample clips' frame rate (data_samples/README.md)


pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.fixture(scope="module")
def fitted(anny):
    """Person 0 of tagging_s01, 20 frames of gt joints with 1 cm noise per coordinate, default fit."""
    frames = np.arange(21, 41)
    meshes, skipped = fit_meshes(refined_from_gt(CLIP, frames, [0], noise_m=0.01), anny, FPS)
    return meshes, skipped


def test_fit_meshes_on_gt_joints_meets_the_targets(fitted, anny):
    meshes, skipped = fitted
    assert skipped == {} and meshes.persons() == [0] and meshes.model == "anny"
    assert meshes.num_rows == 20 and meshes.valid.all()
    assert meshes.shape.shape == (20, anny.num_shape) and np.ptp(meshes.shape, axis=0).max() == 0  # one shape
    assert meshes.pose.shape == (20, anny.num_pose_joints, 3) and meshes.joints.shape == (20, 17, 3)
    figures = evaluate_meshes(meshes, CLIP, body=anny)
    print(figures)
    # The acceptance targets: mesh_mpjpe <= 3 cm, PVE <= 5 cm (measured here 1.0 cm / 2.3 cm / 1.6 cm
    # Chamfer). Chamfer can only be below PVE's order (nearest points, not corresponding ones).
    assert figures["mesh_mpjpe_m"] <= 0.03
    assert figures["mesh_pve_m"] <= 0.05
    assert 0.0 < figures["mesh_chamfer_m"] <= figures["mesh_pve_m"]
    # The residual to 1 cm-per-axis noisy targets (1.6 cm mean 3D noise) lies between 0.5 and 3 cm.
    assert 0.005 < meshes.fit_error_m["0"] < 0.03


def test_a_wrong_fit_raises_every_error_figure(fitted, anny):
    meshes, _ = fitted
    good = evaluate_meshes(meshes, CLIP, body=anny)
    shift = np.array([0.10, 0.0, 0.0])  # the whole body 10 cm off
    wrong = dataclasses.replace(meshes, transl=meshes.transl + shift, joints=meshes.joints + shift)
    bad = evaluate_meshes(wrong, CLIP, body=anny)
    # A rigid 10 cm shift moves every joint and vertex by exactly 10 cm on top of errors of 1-3 cm:
    # MPJPE and PVE then lie within 10 cm +- the good errors; Chamfer grows by several cm.
    for key in ("mesh_mpjpe_m", "mesh_pve_m"):
        assert 0.1 - good[key] - 1e-9 <= bad[key] <= 0.1 + good[key] + 1e-9, (key, good[key], bad[key])
    assert bad["mesh_chamfer_m"] > good["mesh_chamfer_m"] + 0.03


def test_world_to_gt_similarity_is_applied(fitted, anny):
    from eh_core.calibration.alignment import Similarity

    meshes, _ = fitted
    good = evaluate_meshes(meshes, CLIP, body=anny)
    # A product in another world (rotated 90 deg about z, moved), with the similarity that maps it back.
    rot = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    to_other = Similarity(1.0, rot, np.array([3.0, -2.0, 0.5]))
    moved = meshes_in_other_world(meshes, to_other)
    back = evaluate_meshes(moved, CLIP, world_to_gt=to_other.inverse(), body=anny)
    # Same bodies after the round trip: equal up to float64 rounding and Chamfer's sampling of
    # the (identical) surfaces: 1e-6 m.
    for key in ("mesh_mpjpe_m", "mesh_pve_m", "mesh_chamfer_m"):
        assert back[key] == pytest.approx(good[key], abs=1e-6), key
    assert evaluate_meshes(moved, CLIP, body=anny)["mesh_mpjpe_m"] > 1.0  # without it: metres off


def meshes_in_other_world(meshes: Meshes, sim) -> Meshes:
    """The same bodies placed in the world ``sim`` maps into (rotation about the pelvis composed)."""
    from scipy.spatial.transform import Rotation

    orient = (Rotation.from_matrix(sim.R) * Rotation.from_rotvec(meshes.global_orient)).as_rotvec()
    return dataclasses.replace(meshes, global_orient=orient, transl=sim.apply(meshes.transl), joints=sim.apply(meshes.joints))


def test_gt_meshes_score_zero_and_vertices_are_rebuilt_exactly(anny):
    truth = meshes_from_ground_truth(CLIP, anny)
    assert truth.persons() == [0, 1, 2] and truth.num_rows == 180 and truth.valid.all()
    truth = truth.select(truth.frame <= 20)  # 20 frames a person keep the evaluation quick
    assert truth.num_rows == 60 and truth.pose.shape[0] == 60 and truth.skipped == {}
    frames = np.array([5, 12, 20])
    rebuilt = mesh_vertices(truth, anny, 1, frames)
    expected = gt_vertices(CLIP, 1, frames)
    assert rebuilt.shape == (3, expected.shape[1], 3)
    # Exact up to gt's float32 storage of the vertices (1e-5 m at a few metres from the origin).
    np.testing.assert_allclose(rebuilt, expected, atol=1e-5)
    figures = evaluate_meshes(truth, CLIP, body=anny)
    assert figures["mesh_mpjpe_m"] == pytest.approx(0.0, abs=1e-6)  # gt joints are stored as they are
    assert figures["mesh_pve_m"] == pytest.approx(0.0, abs=1e-5)  # float32 gt vertices
    # Chamfer of two identical surfaces sampled with the same seed: 0 up to float32 rounding.
    assert figures["mesh_chamfer_m"] == pytest.approx(0.0, abs=1e-4)


def test_product_round_trip_through_arrow_and_parquet(fitted, tmp_path):
    meshes, _ = fitted
    with_skip = dataclasses.replace(meshes, skipped={"7": {"reason": "only 3 of 60 frames", "num_valid_frames": 3}})
    for back in (Meshes.from_table(with_skip.to_table()),
                 (write_product(with_skip, tmp_path / "m.parquet"), read_product(tmp_path / "m.parquet", Meshes))[1]):
        for f in dataclasses.fields(Meshes):
            a, b = getattr(with_skip, f.name), getattr(back, f.name)
            if isinstance(a, np.ndarray):
                assert a.dtype == b.dtype and a.shape == b.shape, f.name
                np.testing.assert_array_equal(a, b, err_msg=f.name)  # bit-exact: Arrow stores the dtype
            else:
                assert a == b, f.name
    table = meshes.to_table().replace_schema_metadata({**meshes.to_table().schema.metadata, b"eh.schema_version": b"99"})
    with pytest.raises(ProductSchemaError, match="schema version 99"):
        Meshes.from_table(table)


def test_all_skipped_gives_an_empty_product_that_round_trips(anny):
    short = refined_from_gt(CLIP, np.arange(1, 6), [0, 2])  # 5 frames < min_valid_frames (10)
    meshes, skipped = fit_meshes(short, anny, FPS, FitSettings())
    assert sorted(skipped) == [0, 2] and meshes.num_rows == 0 and meshes.persons() == []
    assert "only 5 of 5 frames" in meshes.skipped["0"]["reason"]
    back = Meshes.from_table(meshes.to_table())
    assert back.num_rows == 0 and back.pose.shape == (0, anny.num_pose_joints, 3) and back.skipped == meshes.skipped
    with pytest.raises(KeyError, match="person 0 has no mesh .skipped: only 5"):
        mesh_vertices(meshes, anny, 0)
    figures = evaluate_meshes(meshes, CLIP, body=anny)
    assert figures["mesh_persons_skipped"] == 2 and np.isnan(figures["mesh_mpjpe_m"])


def test_unobserved_joints_do_not_count_unless_weighted(anny):
    frames = np.arange(1, 13)
    poses = refined_from_gt(CLIP, frames, [0])
    observed = poses.observed.copy()
    observed[4:, 6:] = False  # from frame 5 on only 6 observed joints: below min_joints_per_frame=7
    cfg = FitSettings(iters_global=2, iters_shape=2, iters_pose=2, min_joints_per_frame=7)
    _, skipped = fit_meshes(dataclasses.replace(poses, observed=observed), anny, FPS, cfg)
    assert 0 in skipped and skipped[0].num_valid_frames == 4
    meshes, skipped = fit_meshes(dataclasses.replace(poses, observed=observed), anny, FPS, cfg, filled_joint_weight=0.5)
    assert skipped == {} and meshes.valid.all()
    with pytest.raises(ValueError, match="filled_joint_weight"):
        fit_meshes(poses, anny, FPS, cfg, filled_joint_weight=2.0)


def test_vertices_need_the_same_model_and_known_frames(fitted, anny, tmp_path):
    from eh_core.body.smpl_model import SMPLBody, write_fake_smpl_file

    meshes, _ = fitted
    smpl = SMPLBody(write_fake_smpl_file(tmp_path / "SMPL_NEUTRAL.pkl"), device="cpu")
    with pytest.raises(ValueError, match="fitted with 'anny'"):
        mesh_vertices(meshes, smpl, 0)
    with pytest.raises(KeyError, match=r"frame\(s\) \[99\]"):
        mesh_vertices(meshes, anny, 0, [30, 99])
    assert mesh_vertices(meshes, anny, 0, [30]).shape == (1, len(gt_vertices(CLIP, 0, [30])[0]), 3)


def test_smpl_fit_reports_no_pve(tmp_path, monkeypatch):
    import eh_core.evaluation.meshes as mesh_eval
    from eh_core.body.smpl_model import SMPLBody, write_fake_smpl_file

    smpl = SMPLBody(write_fake_smpl_file(tmp_path / "SMPL_NEUTRAL.pkl"), device="cpu")
    meshes, _ = fit_meshes(refined_from_gt(CLIP, np.arange(1, 13), [0]), smpl, FPS,
                           FitSettings(iters_global=10, iters_shape=2, iters_pose=2))
    # The fake SMPL file's random surface is huge and spiky: even sampling of 3,000 points on it
    # takes seconds; 50 are enough to show the key is computed.
    monkeypatch.setattr(mesh_eval, "CHAMFER_SAMPLES", 50)
    figures = evaluate_meshes(meshes, CLIP, body=smpl)
    assert meshes.model == "smpl" and np.isnan(figures["mesh_pve_m"])  # no vertex correspondence to Anny
    assert np.isfinite(figures["mesh_mpjpe_m"]) and np.isfinite(figures["mesh_chamfer_m"])
    assert np.isnan(evaluate_meshes(meshes, CLIP)["mesh_chamfer_m"])  # no SMPL body given: cannot rebuild


def test_registered_for_eval_annotation(fitted):
    meshes, _ = fitted
    assert evaluators()["meshes"] is evaluate_meshes and product_classes()["meshes"] is Meshes
    from eh_core.camera_poses import camera_poses_from_ground_truth

    figures = evaluate_products(CLIP, {"camera_poses": camera_poses_from_ground_truth(CLIP), "meshes": meshes})
    assert figures["mesh_mpjpe_m"] <= 0.03 and "camera_rotation_error_deg_median" in figures


def test_draw_meshes_fills_each_body_in_its_colour(anny):
    from eh_core.camera_poses import camera_poses_from_ground_truth
    from eh_core.capture.layout import read_manifest
    from eh_core.drawing import draw_meshes, person_colour

    truth = meshes_from_ground_truth(CLIP, anny)
    view, frame = read_manifest(CLIP).exo_cameras[0], 31
    camera = camera_poses_from_ground_truth(CLIP).posed_camera(view, frame)
    image = np.zeros((camera.height, camera.width, 3), np.uint8)
    bodies = [(p, mesh_vertices(truth, anny, p, [frame])[0], anny.faces) for p in truth.persons()]
    draw_meshes(image, camera, bodies, alpha=1.0)
    assert (image.any(axis=2)).mean() > 0.005  # three people in a 576x324 view: > 0.5 % of the pixels
    checked = 0
    for person, vertices, _ in bodies:
        # The pelvis (the model origin) lies inside the body: its pixel is the person's colour,
        # shaded (0.35-1 of it), so its largest channel is the colour's largest channel.
        u, v = np.round(camera.world_to_pixel(truth.transl[truth.rows(person, [frame])[0]])).astype(int)
        if 0 <= u < camera.width and 0 <= v < camera.height:
            colour = np.asarray(person_colour(person))
            assert image[v, u].any() and np.argmax(image[v, u]) == np.argmax(colour), (person, image[v, u])
            checked += 1
    assert checked >= 2  # cam01 sees all three people at frame 31 (the thumbnail)


def test_tracks_fitted_at_once_give_the_same_product(anny):
    """Three tracks on three threads against one at a time: every column bit-identical (each track
    is its own fit on one torch thread), skipped tracks included."""
    poses = refined_from_gt(CLIP, np.arange(21, 33), [0, 1, 2])
    observed = poses.observed.copy()
    observed[poses.person == 1] = False  # person 1: no observed joint, skipped
    poses = dataclasses.replace(poses, observed=observed)
    cfg = FitSettings(iters_global=3, iters_shape=3, iters_pose=5)
    serial, skipped_serial = fit_meshes(poses, anny, FPS, cfg, workers=1)
    threaded, skipped_threaded = fit_meshes(poses, anny, FPS, cfg, workers=3)
    assert list(skipped_serial) == list(skipped_threaded) == [1]
    assert serial.persons() == threaded.persons() == [0, 2]
    for field in dataclasses.fields(Meshes):
        a, b = getattr(serial, field.name), getattr(threaded, field.name)
        if isinstance(a, np.ndarray):
            assert np.array_equal(a, b, equal_nan=a.dtype.kind == "f"), field.name
        else:
            assert a == b, field.name
    with pytest.raises(ValueError, match="workers must be >= 1"):
        fit_meshes(poses, anny, FPS, cfg, workers=0)
