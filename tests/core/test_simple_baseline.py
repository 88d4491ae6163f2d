"""SimpleBaseline roots: the ground-contact estimator on synthetic cameras with a known person
(pinhole, fisheye, an image in sensor orientation), its rejections, ``ego_frames`` on a sample
clip, and the monocular-depth estimator with an ONNX depth model built here."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import onnx
import pytest
from onnx import TensorProto, helper, numpy_helper

from eh_core.camera_poses import camera_poses_from_ground_truth
from eh_core.cameras import OpenCVFisheyeCamera, PinholeCamera, PosedCamera
from eh_core.capture import read_manifest
from eh_core.capture.groundtruth import read_ground_truth
from eh_core.tracking.roots import (
    EgoFrame,
    GroundContactConfig,
    GroundContactRootEstimator,
    MonocularDepthConfig,
    MonocularDepthRootEstimator,
    OnnxDepthModel,
    OnnxDepthSettings,
    RootEstimator,
    ego_frames,
)

DATA = Path(__file__).resolve().parents[2] / "data_samples"
K = np.array([[200.0, 0, 159.5], [0, 200.0, 119.5], [0, 0, 1]])
CENTRE = np.array([0.0, 0.0, 1.6])  # a wearer's eye height
UP = np.array([0.0, 0.0, 1.0])


def _frame(camera: PosedCamera, rgb_path: Path = Path("unused.jpg")) -> EgoFrame:
    return EgoFrame(device="aria01", frame=1, rgb_path=rgb_path, left_path=None, right_path=None,
                    camera=camera, ground_normal=UP.copy(), ground_offset=0.0)


def _level_camera(model) -> PosedCamera:
    """Looking along world +y, level (image y = world down): vertical lines stay vertical."""
    return PosedCamera.look_at(model, CENTRE, target=CENTRE + (0.0, 1.0, 0.0))


def _root_over(contact: np.ndarray, offset: float = 0.1, height: float = 0.9) -> np.ndarray:
    """The pelvis the estimator should give for a ground contact: ``offset`` farther from the
    camera along the ground, ``height`` up."""
    away = (contact - CENTRE) * (1.0, 1.0, 0.0)
    return contact + offset * away / np.linalg.norm(away) + height * UP


def _box_on_contact(camera: PosedCamera, contact_world: np.ndarray, half_width: float = 15.0,
                    height: float = 120.0) -> np.ndarray:
    """A person box whose bottom-centre is the projection of ``contact_world`` (level camera)."""
    u, v = camera.world_to_pixel(contact_world[None])[0]
    return np.array([[u - half_width, v - height, u + half_width, v]])


@pytest.mark.parametrize("lens", ["pinhole", "fisheye"])
def test_ground_contact_recovers_a_known_root(lens):
    if lens == "pinhole":
        model = PinholeCamera(K, 320, 240)
        contacts = [np.array([0.8, 4.0, 0.0]), np.array([-1.5, 6.5, 0.0]), np.array([0.0, 3.0, 0.0])]
    else:
        # On the image's middle column a level fisheye keeps vertical lines straight (symmetry),
        # so the box's bottom-centre is the contact pixel exactly there.
        model = OpenCVFisheyeCamera(K, [0.05, -0.01, 0.002, 0.0], 320, 240)
        contacts = [np.array([0.0, 3.0, 0.0]), np.array([0.0, 7.0, 0.0])]
    camera = _level_camera(model)
    estimator = GroundContactRootEstimator(GroundContactConfig(root_height_m=0.9, contact_offset_m=0.1))
    assert isinstance(estimator, RootEstimator) and estimator.name == "ground_contact"
    boxes = np.concatenate([_box_on_contact(camera, c) for c in contacts])
    roots_cam = estimator.estimate(_frame(camera), boxes)
    expected = camera.world_to_camera(np.array([_root_over(c) for c in contacts]))
    # exact geometry both ways (project, then unproject + plane); fisheye unprojection is an
    # iterative inverse, accurate to ~1e-9 px, i.e. well under a micrometre at 7 m
    np.testing.assert_allclose(roots_cam, expected, atol=1e-6)
    bare = GroundContactRootEstimator(GroundContactConfig(root_height_m=1.0, contact_offset_m=0.0))
    expected = camera.world_to_camera(np.array([_root_over(c, 0.0, 1.0) for c in contacts]))
    np.testing.assert_allclose(bare.estimate(_frame(camera), boxes), expected, atol=1e-6)  # the settings act


def test_ground_contact_uses_the_box_side_that_faces_the_ground_in_a_turned_image():
    # Camera rolled 90 degrees (an Aria RGB image in sensor orientation): world down = image +x,
    # so the feet are at the middle of the box's right side, not its bottom.
    R = np.stack([(0.0, 0.0, -1.0), (-1.0, 0.0, 0.0), (0.0, 1.0, 0.0)])  # rows: camera x, y, z in world
    camera = PosedCamera.from_world_to_camera(PinholeCamera(K, 320, 240), R, -R @ CENTRE)
    contact = np.array([0.5, 4.0, 0.0])
    u, v = camera.world_to_pixel(contact[None])[0]
    box = np.array([[u - 110.0, v - 15.0, u, v + 15.0]])  # lying sideways, right edge on the contact
    root = GroundContactRootEstimator().estimate(_frame(camera), box)
    np.testing.assert_allclose(root[0], camera.world_to_camera(_root_over(contact)[None])[0], atol=1e-6)
    upright = np.array([[u - 15.0, v - 120.0, u + 15.0, v]])  # the bottom-centre rule would pick this
    wrong = GroundContactRootEstimator().estimate(_frame(camera), upright)
    assert np.linalg.norm(wrong[0] - root[0]) > 0.1  # it is not what the estimator does here


def test_rays_above_the_horizon_too_far_or_cut_off_give_nan():
    camera = _level_camera(PinholeCamera(K, 320, 240))
    estimator = GroundContactRootEstimator(GroundContactConfig(max_distance_m=20.0))
    boxes = np.array([
        [140.0, 20.0, 180.0, 100.0],  # bottom above the horizon (v = 119.5): the ray never meets the floor
        [150.0, 80.0, 170.0, 119.0],  # just below the horizon: meets the floor ~640 m away
        [140.0, 60.0, 180.0, 239.5],  # bottom on the image border: feet cut off
        _box_on_contact(camera, np.array([0.2, 5.0, 0.0]))[0],  # a normal person
    ])
    roots = estimator.estimate(_frame(camera), boxes)
    assert np.isnan(roots[:3]).all()
    assert np.isfinite(roots[3]).all()
    kept = GroundContactRootEstimator(GroundContactConfig(reject_truncated=False)).estimate(_frame(camera), boxes[2:3])
    assert np.isfinite(kept).all()  # the border rule, not the geometry, rejected it
    assert GroundContactRootEstimator().estimate(_frame(camera), np.zeros((0, 4))).shape == (0, 3)
    with pytest.raises(ValueError, match="boxes must be"):
        estimator.estimate(_frame(camera), np.zeros((2, 3)))


def test_ego_frames_and_roots_on_a_sample_clip():
    clip = DATA / "fencing_s02"
    manifest = read_manifest(clip)
    poses = camera_poses_from_ground_truth(clip)
    frames = ego_frames(clip, manifest, poses, "aria02")
    assert [f.frame for f in frames] == manifest.frames
    assert frames[0].rgb_path == clip / "ego/aria02/images/rgb/00001.jpg" and frames[0].rgb_path.is_file()
    assert frames[0].left_path.is_file() and frames[0].right_path.is_file()
    np.testing.assert_allclose(frames[3].camera.T_world_cam, poses.pose("aria02/rgb", frames[3].frame), atol=1e-12)
    with pytest.raises(ValueError, match="aria09"):
        ego_frames(clip, manifest, poses, "aria09")
    # Roots from the true visible boxes against the true pelvis (mid-hip): the fisheye RGB camera
    # in sensor orientation, wearers with head motion, 1.5-2 m statures.
    gt = read_ground_truth(clip)
    pelvis = {(int(p), int(f)): (j[11] + j[12]) / 2 for p, f, j in zip(gt.joints3d.person_id, gt.joints3d.frame,
                                                                       gt.joints3d.joints)}
    b = gt.boxes2d
    estimator, errors = GroundContactRootEstimator(), []
    for frame in frames:
        rows = np.flatnonzero((b.view == "aria02/rgb") & (b.frame == frame.frame) & (b.visible_fraction >= 0.3))
        roots = frame.camera.T_world_cam[:3, :3] @ estimator.estimate(frame, b.box_visible[rows]).T
        roots = roots.T + frame.camera.center
        errors += [np.linalg.norm(r - pelvis[(int(b.person_id[i]), frame.frame)]) for r, i in zip(roots, rows)
                   if np.isfinite(r).all()]
    assert len(errors) > 30
    # measured median 0.17 m (stature spread +-0.13 m, roots still ~8 cm too near, feet cut off
    # at the image edge of a fisheye); 0.3 m still separates people a stride apart
    assert np.median(errors) < 0.3, np.median(errors)


# ----------------------------------------------------------------------------- depth
def _depth_graph(path: Path, input_hw: tuple[int, int], offset: float, output_rank: int = 4) -> None:
    """depth = (normalised red channel) + offset at the network's resolution: a real function of
    what the model is fed, so the pre-processing (resize, /255, mean/std) shows in the output."""
    starts = numpy_helper.from_array(np.array([0], np.int64), "starts")
    ends = numpy_helper.from_array(np.array([1], np.int64), "ends")
    axes = numpy_helper.from_array(np.array([1], np.int64), "axes")
    add = numpy_helper.from_array(np.array(offset, np.float32), "offset")
    nodes = [helper.make_node("Slice", ["image", "starts", "ends", "axes"], ["red"]),
             helper.make_node("Add", ["red", "offset"], ["depth4" if output_rank == 3 else "depth"])]
    initializer = [starts, ends, axes, add]
    out_shape = [1, 1, *input_hw]
    if output_rank == 3:
        squeeze_axes = numpy_helper.from_array(np.array([1], np.int64), "squeeze_axes")
        nodes.append(helper.make_node("Squeeze", ["depth4", "squeeze_axes"], ["depth"]))
        initializer.append(squeeze_axes)
        out_shape = [1, *input_hw]
    graph = helper.make_graph(
        nodes, "tiny_depth",
        [helper.make_tensor_value_info("image", TensorProto.FLOAT, [1, 3, *input_hw])],
        [helper.make_tensor_value_info("depth", TensorProto.FLOAT, out_shape)], initializer=initializer)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8  # onnxruntime 1.17+ reads IR 8
    onnx.checker.check_model(model)
    onnx.save(model, str(path))


def _two_tone(h: int = 48, w: int = 64) -> np.ndarray:
    image = np.zeros((h, w, 3), np.uint8)
    image[:, : w // 2, 0] = 200  # left half red 200, right half red 100 (RGB order)
    image[:, w // 2:, 0] = 100
    image[..., 1:] = 50
    return image


def test_onnx_depth_model_preprocesses_runs_and_resizes_back(tmp_path):
    path = tmp_path / "depth.onnx"
    _depth_graph(path, (12, 16), offset=3.0)
    model = OnnxDepthModel(path, input_size=(16, 12))
    depth = model.depth(_two_tone())
    assert depth.shape == (48, 64) and depth.dtype == np.float32
    red = lambda value: (value / 255.0 - 0.485) / 0.229 + 3.0  # noqa: E731  ImageNet normalisation + offset
    # away from the half boundary, the bilinear down/up sampling keeps the constant values;
    # float32 arithmetic: 1e-5
    np.testing.assert_allclose(depth[:, :24], red(200), rtol=1e-5)
    np.testing.assert_allclose(depth[:, 40:], red(100), rtol=1e-5)
    assert red(100) < depth[0, 32] < red(200) or red(100) < depth[0, 31] < red(200)  # the resized edge

    inverse = OnnxDepthModel(path, input_size=(16, 12), settings=OnnxDepthSettings(output="inverse_depth", scale=2.0))
    np.testing.assert_allclose(inverse.depth(_two_tone())[:, :24], 2.0 / red(200), rtol=1e-5)

    rank3 = tmp_path / "depth3.onnx"
    _depth_graph(rank3, (12, 16), offset=3.0, output_rank=3)
    np.testing.assert_allclose(OnnxDepthModel(rank3, (16, 12)).depth(_two_tone()), depth, rtol=1e-6)

    negative = tmp_path / "negative.onnx"
    _depth_graph(negative, (12, 16), offset=-10.0)
    assert np.isnan(OnnxDepthModel(negative, (16, 12)).depth(_two_tone())).all()  # no depth <= 0 passes
    with pytest.raises(FileNotFoundError, match="missing.onnx"):
        OnnxDepthModel(tmp_path / "missing.onnx", (16, 12))
    (tmp_path / "bad.onnx").write_bytes(b"not a model")
    with pytest.raises(ValueError, match="bad.onnx"):
        OnnxDepthModel(tmp_path / "bad.onnx", (16, 12))
    with pytest.raises(ValueError, match="uint8"):
        model.depth(np.zeros((48, 64, 3), np.float32))


def test_monocular_depth_root_is_the_centre_ray_at_the_depth_in_the_box_plus_half_a_body(tmp_path):
    path = tmp_path / "depth.onnx"
    _depth_graph(path, (12, 16), offset=3.0)
    image_path = tmp_path / "00001.png"  # lossless, so the depth is exactly the model's
    cv2.imwrite(str(image_path), _two_tone()[:, :, ::-1])
    camera = _level_camera(PinholeCamera(np.array([[50.0, 0, 31.5], [0, 50.0, 23.5], [0, 0, 1]]), 64, 48))
    estimator = MonocularDepthRootEstimator(OnnxDepthModel(path, (16, 12)), MonocularDepthConfig(half_body_depth_m=0.1))
    assert isinstance(estimator, RootEstimator) and estimator.name == "simple_baseline"  # the paper's SimpleBaseline
    boxes = np.array([[4.0, 10.0, 20.0, 40.0], [44.0, 2.0, 60.0, 30.0]])
    roots = estimator.estimate(_frame(camera, image_path), boxes)
    red = lambda value: (value / 255.0 - 0.485) / 0.229 + 3.0  # noqa: E731
    np.testing.assert_allclose(roots[:, 2], [red(200) + 0.1, red(100) + 0.1], rtol=1e-5)  # z-depth, float32 map
    centres = (boxes[:, :2] + boxes[:, 2:]) / 2
    np.testing.assert_allclose(camera.model.project(roots), centres, atol=1e-6)  # on the centre ray
    assert np.isnan(estimator.estimate(_frame(camera, image_path), np.array([[200.0, 200.0, 210.0, 220.0]]))).all()
    # The paper's default: the *mean* depth over the whole box. A box with about 2/3 of its pixel
    # columns in the left (red 200) half: mean ~ 2/3 d(200) + 1/3 d(100); median d(200).
    straddle = np.array([[15.5, 10.0, 39.5, 30.0]])  # pixel columns 16..40: 16 left of 32, 9 right
    paper = MonocularDepthRootEstimator(OnnxDepthModel(path, (16, 12)))
    assert paper.config.statistic == "mean" and paper.config.central_fraction == 1.0
    z = paper.estimate(_frame(camera, image_path), straddle)[0, 2]
    median = MonocularDepthRootEstimator(OnnxDepthModel(path, (16, 12)), MonocularDepthConfig(statistic="median"))
    z_median = median.estimate(_frame(camera, image_path), straddle)[0, 2]
    assert z_median == pytest.approx(red(200), rel=1e-5)
    assert z == pytest.approx(2 / 3 * red(200) + 1 / 3 * red(100), rel=2e-2)  # bilinear resize blurs the edge
    with pytest.raises(ValueError, match="statistic"):
        MonocularDepthRootEstimator(OnnxDepthModel(path, (16, 12)), MonocularDepthConfig(statistic="mode"))
    with pytest.raises(Exception, match="00002.png"):
        estimator.estimate(_frame(camera, tmp_path / "00002.png"), boxes)
