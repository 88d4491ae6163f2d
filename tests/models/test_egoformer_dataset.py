"""The EgoFormer dataset built from the annotation products of a sample clip, and the EgoFormer
root estimator on a model trained for a few steps on it.

The products are made with the eh_core functions the assets call (camera poses: the gt oracle,
so the test is about the dataset, not calibration)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from eh_core.capture import CaptureFormatError
from eh_core.cameras.models import PinholeCamera
from eh_core.meshes import Meshes
from eh_core.tracking.roots import RootEstimator, ego_frames
from eh_models.annotation_dataset import (ConcatEgoFormerDataset, body_vector, body_vector_size,
                                          build_annotation_dataset)
from eh_models.bev import BevGrid
from eh_models.config import tiny_config
from eh_models.dataset import (INPUT_KEYS, crop_windows, instance_inputs, read_image, turn_points, turn_rotation,
                               validate_sample)
from eh_models.model_product import train_model_product
from eh_models.root_estimator import EgoFormerRootEstimator, ground_frame

from annotation_products import CLIP, sample_products, stand_in_meshes

torch.set_num_threads(1)
CONFIG = tiny_config(epochs=1)  # a few steps: the estimator tests need a model, not a good one


@pytest.fixture(scope="module")
def products():
    return sample_products()


@pytest.fixture(scope="module")
def dataset(products):
    p = products
    return build_annotation_dataset(CLIP, p["clip_manifest"], p["camera_poses"], p["boxes_2d"], p["poses_3d_refined"],
                                    p["poses_2d"], None, CONFIG)


def test_one_sample_per_visible_ego_rgb_box_with_valid_shapes(dataset, products):
    boxes = products["boxes_2d"]
    ego_rgb = np.char.endswith(boxes.view.astype(str), "/rgb")
    assert len(dataset) == int((ego_rgb & boxes.visible).sum()) > 50  # gt poses: every frame has a pose
    assert dataset.skipped == {"not_visible": int((ego_rgb & ~boxes.visible).sum()), "no_camera_pose": 0}
    assert {r.view for r in dataset.records} == {"aria01/rgb", "aria02/rgb", "aria03/rgb"}
    wearers = products["clip_manifest"].wearers
    assert all(r.person != wearers[r.view.split("/")[0]] for r in dataset.records)  # never the wearer themself
    for i in range(0, len(dataset), 7):
        sample = dataset[i]
        validate_sample(sample, CONFIG)
        assert not sample["body_valid"] and torch.all(sample["body"] == 0)  # meshes=None
        assert sample["mask"].sum() >= 1 and set(sample["mask"].unique().tolist()) <= {0.0, 1.0}
        for key in INPUT_KEYS:
            assert torch.isfinite(sample[key]).all(), key
    # Most boxes have confident 2D keypoints in their crop (simulated estimator: ~90 %).
    weights = torch.stack([dataset[i]["joint_weights"] for i in range(len(dataset))])
    assert weights.mean() > 0.7


def test_root_target_reprojects_into_its_box(dataset, products):
    poses = products["camera_poses"]
    checked = 0
    for r in dataset.records:
        camera = poses.posed_camera(r.view, r.frame)
        assert np.isfinite(r.root_cam).all()  # refined poses fill every frame of every track
        px = camera.model.project(r.root_cam[None])[0]
        if not (np.isfinite(px).all() and -0.5 <= px[0] <= camera.width - 0.5 and -0.5 <= px[1] <= camera.height - 0.5):
            continue  # a person cut off by the image border: the pelvis is outside the (clipped) box
        # 1 px: the boxes are clipped to the image and refined by detections; the pelvis of a
        # whole person lies well inside its box, so a wrong frame or camera would miss by far more.
        assert r.box[0] - 1 <= px[0] <= r.box[2] + 1 and r.box[1] - 1 <= px[1] <= r.box[3] + 1, (r.view, r.frame)
        checked += 1
    assert checked > 0.85 * len(dataset.records)


def test_upright_frame_points_down_and_bev_peaks_at_the_root_bin(dataset, products):
    grid = BevGrid.from_config(CONFIG)
    poses = products["camera_poses"]
    normal, _ = poses.ground_plane
    in_grid = 0
    for i, r in enumerate(dataset.records):
        down_cam = poses.posed_camera(r.view, r.frame).R @ -normal
        down_up = turn_rotation(r.turns) @ down_cam
        # In the upright frame, world down seen in the image plane is within 45 deg of +y (the
        # head's roll and pitch stay below that). Sensor-orientation Aria RGB (image x points down)
        # needs a quarter turn for it; RGB stored upright (the release layout) needs none.
        assert down_up[1] >= abs(down_up[0])
        if products["clip_manifest"].aria_orientation == "sensor":
            assert not down_cam[1] >= abs(down_cam[0])
        else:
            assert r.turns == 0
        sample = dataset[i]
        root_up = turn_rotation(r.turns) @ r.root_cam
        np.testing.assert_allclose(sample["root_cam"].numpy(), root_up, atol=1e-5)  # float32 of metres
        bins, ok = grid.root_to_bin(torch.from_numpy(root_up)[None])
        if not ok[0]:
            assert sample["bev"].abs().max() == 0  # off the grid: no target blob
            continue
        in_grid += 1
        np.testing.assert_allclose(sample["bev_bin"].numpy(), bins[0].numpy(), atol=1e-5)
        peak = grid.decode(sample["bev"][None], "argmax")[0]
        assert torch.equal(peak, torch.round(sample["bev_bin"]))
        interior = (bins[0] >= 1).all() and bins[0, 0] <= grid.bins_rho - 2 and bins[0, 1] <= grid.bins_phi - 2
        if not interior:
            continue  # the quadratic refinement needs a neighbour on each side (argmax at the border)
        # The decoded (quadratic) peak maps back to the root's x, z (exact for a Gaussian; 1 cm
        # allows float32 heatmaps and the log-polar bins).
        root_back = grid.bin_to_root(grid.decode(sample["bev"][None].double())[0:1], float(root_up[1]))[0]
        np.testing.assert_allclose(root_back.numpy()[[0, 2]], root_up[[0, 2]], atol=0.01)
    assert in_grid > 0.8 * len(dataset)


def test_pose_heatmaps_peak_at_the_keypoints_and_the_crop_holds_the_box(dataset):
    hh, hw = CONFIG.heatmap_size
    for i in range(0, len(dataset), 5):
        r, sample = dataset.records[i], dataset[i]
        size = (256, 256)  # the sample clip's Aria RGB
        window = crop_windows(turn_points(r.box.reshape(2, 2), r.turns, size).reshape(1, 4), CONFIG)[0]
        turned = turn_points(r.box.reshape(2, 2), r.turns, size)
        lo, hi = turned.min(0), turned.max(0)
        assert window[0] <= lo[0] and window[1] <= lo[1] and window[0] + window[2] >= hi[0] and window[1] + window[3] >= hi[1]
        assert window[2] / window[3] == pytest.approx(CONFIG.image_width / CONFIG.image_height)
        for j in np.flatnonzero(sample["joint_weights"].numpy() > 0):
            x, y = sample["joints_2d"][j].tolist()
            row, col = np.unravel_index(int(sample["pose"][j].argmax()), (hh, hw))
            assert abs(col - x) <= 0.5 + 1e-6 and abs(row - y) <= 0.5 + 1e-6  # the nearest heatmap pixel


def test_turned_pixels_match_the_turned_camera():
    # A centred pinhole camera: turning the image by k quarter turns (np.rot90) must equal
    # projecting through the camera rotated by turn_rotation(k) (square image: same intrinsics).
    size = 101
    camera = PinholeCamera(np.array([[80.0, 0, (size - 1) / 2], [0, 80.0, (size - 1) / 2], [0, 0, 1]]), size, size)
    points = np.array([[0.3, -0.2, 2.0], [-0.5, 0.4, 3.0]])
    for turns in (-1, 1, 2):
        expected = camera.project(points @ turn_rotation(turns).T)
        np.testing.assert_allclose(turn_points(camera.project(points), turns, (size, size)), expected, atol=1e-9)
        image = np.zeros((size, size), np.uint8)
        image[int(round(camera.project(points)[0, 1])), int(round(camera.project(points)[0, 0]))] = 255
        row, col = np.unravel_index(np.rot90(image, turns).argmax(), image.shape)
        np.testing.assert_allclose([col, row], np.round(expected[0]), atol=0.5 + 1e-9)


def test_meshes_rows_become_body_targets(products):
    p = products
    meshes = stand_in_meshes(p["poses_3d_refined"])
    size = body_vector_size(meshes)
    assert size == 3 + 6 + 2 * 6  # the paper's parametrisation: shape, 6D global orientation, 6D joints
    with pytest.raises(ValueError, match="meshes give 21 body parameters, config.num_body_params is 10"):
        build_annotation_dataset(CLIP, p["clip_manifest"], p["camera_poses"], p["boxes_2d"], p["poses_3d_refined"],
                                 p["poses_2d"], meshes, CONFIG)
    config = CONFIG.replace(num_body_params=size)
    ds = build_annotation_dataset(CLIP, p["clip_manifest"], p["camera_poses"], p["boxes_2d"], p["poses_3d_refined"],
                                  p["poses_2d"], meshes, config)
    rows = {(int(a), int(b)): i for i, (a, b) in enumerate(zip(meshes.person, meshes.frame))}
    valid = [bool(meshes.valid[rows[(r.person, r.frame)]]) for r in ds.records]
    assert [r.body_valid for r in ds.records] == valid and 0 < sum(valid) < len(valid)
    r = next(r for r in ds.records if r.body_valid)
    m = rows[(r.person, r.frame)]
    R_cam_world = p["camera_poses"].posed_camera(r.view, r.frame).R
    sample = ds[ds.records.index(r)]
    assert sample["body_valid"] and sample["body"].shape == (size,)
    np.testing.assert_allclose(sample["body"][:3].numpy(), meshes.shape[m], atol=1e-6)  # float32
    from scipy.spatial.transform import Rotation
    from eh_models.rotations import matrix_from_6d
    joints = matrix_from_6d(sample["body"][9:].double().reshape(-1, 6)).numpy()  # 6D decodes to the mesh's rotations
    np.testing.assert_allclose(joints, Rotation.from_rotvec(meshes.pose[m].reshape(-1, 3)).as_matrix(), atol=1e-5)
    # The orientation is stored in the camera frame: mapped back to the world it is the mesh's.
    R_cam = matrix_from_6d(sample["body"][3:9].double()).numpy()
    np.testing.assert_allclose(R_cam_world.T @ R_cam, Rotation.from_rotvec(meshes.global_orient[m]).as_matrix(), atol=1e-5)
    np.testing.assert_allclose(body_vector(meshes.shape[m], meshes.global_orient[m], meshes.pose[m], R_cam_world),
                               sample["body"].numpy())
    # Every track skipped (an empty product): no body targets, and the config's size stands.
    empty = Meshes(**{f.name: (getattr(meshes, f.name)[:0] if isinstance(getattr(meshes, f.name), np.ndarray)
                               else getattr(meshes, f.name)) for f in dataclasses.fields(meshes)})
    none = build_annotation_dataset(CLIP, p["clip_manifest"], p["camera_poses"], p["boxes_2d"], p["poses_3d_refined"],
                                    p["poses_2d"], empty, CONFIG)
    assert len(none) == len(ds) and not any(r.body_valid for r in none.records)


def test_missing_image_is_named(products, tmp_path):
    p = products
    with pytest.raises(CaptureFormatError, match=str(tmp_path / "ego" / "aria01" / "images" / "rgb") + r"/\d{5}\.jpg"):
        build_annotation_dataset(tmp_path, p["clip_manifest"], p["camera_poses"], p["boxes_2d"], p["poses_3d_refined"],
                                 p["poses_2d"], None, CONFIG)
    with pytest.raises(CaptureFormatError, match="not a readable image"):
        (tmp_path / "bad.jpg").write_bytes(b"not a jpeg")
        read_image(tmp_path / "bad.jpg")


@pytest.fixture(scope="module")
def trained(dataset, tmp_path_factory):
    return train_model_product(CONFIG, ConcatEgoFormerDataset([dataset]), tmp_path_factory.mktemp("ckpt"))


def test_root_estimator_gives_finite_roots_in_front_of_the_camera(trained, dataset, products):
    p = products
    estimator = trained.root_estimator(device="cpu")
    assert isinstance(estimator, EgoFormerRootEstimator) and isinstance(estimator, RootEstimator)
    assert estimator.root_height_m == pytest.approx(dataset.root_height_m) and 0.5 < estimator.root_height_m < 1.2
    frames = {f.frame: f for f in ego_frames(CLIP, p["clip_manifest"], p["camera_poses"], "aria02")}
    records = [r for r in dataset.records if r.view == "aria02/rgb"]
    frame = frames[records[0].frame]
    boxes = np.stack([r.box for r in records if r.frame == frame.frame] + [np.full(4, np.nan)])
    roots = estimator.estimate(frame, boxes)
    assert roots.shape == (len(boxes), 3)
    assert np.isfinite(roots[:-1]).all() and np.isnan(roots[-1]).all()  # a NaN box gets a NaN row
    assert (roots[:-1, 2] > 0).all()  # in front of the camera (upright turns keep z)
    # y comes from the ground plane: every root is at the training data's pelvis height (1e-9 m:
    # a linear solve in float64).
    world = roots[:-1] @ frame.camera.R + frame.camera.center  # rows: R^T p + centre
    np.testing.assert_allclose(world @ frame.ground_normal + frame.ground_offset, estimator.root_height_m, atol=1e-9)
    assert estimator.estimate(frame, np.zeros((0, 4))).shape == (0, 3)


def test_estimator_inputs_are_the_training_inputs(trained, dataset, products):
    # Same preprocessing code: the estimator's BEV for a box equals the model's on the dataset sample.
    estimator = EgoFormerRootEstimator(trained.checkpoint_path, device="cpu")
    p = products
    r = dataset.records[3]
    frame = {f.frame: f for f in ego_frames(CLIP, p["clip_manifest"], p["camera_poses"], r.view.split("/")[0])}[r.frame]
    sample = dataset[3]
    with torch.no_grad():
        expected = estimator.model(*(sample[k][None] for k in INPUT_KEYS)).bev
    torch.testing.assert_close(estimator.bev(frame, r.box[None], r.turns), expected)
    inputs, _ = instance_inputs(read_image(r.rgb_path), None, None, r.box[None], CONFIG, turns=r.turns)
    assert torch.all(inputs["left"] == 0)  # no SLAM image: the normalised mean, no information


def test_ground_frame_measures_height_above_any_plane():
    normal = np.array([0.3, -0.2, 2.0])  # not unit, tilted
    offset = -1.5
    T = ground_frame(normal, offset)
    np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-12)
    points = np.random.default_rng(0).normal(size=(5, 3))
    height = (points @ normal + offset) / np.linalg.norm(normal)
    np.testing.assert_allclose((points @ T[:3, :3].T + T[:3, 3])[:, 2], height, atol=1e-12)


def test_concatenation_keeps_one_config(dataset):
    both = ConcatEgoFormerDataset([dataset, dataset])
    assert len(both) == 2 * len(dataset) and both.config == CONFIG and both.clips == ["tagging_s01"]
    other = dataclasses.replace(CONFIG, seed=5)
    from eh_models.annotation_dataset import AnnotationEgoFormerDataset
    with pytest.raises(ValueError, match="different configs"):
        ConcatEgoFormerDataset([dataset, AnnotationEgoFormerDataset(other, dataset.records)])
