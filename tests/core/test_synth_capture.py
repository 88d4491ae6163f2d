"""The capture simulator end to end on a tiny clip: layout, determinism, and ground truth that
agrees with the renders, the calibrations and the VIO files.

One tiny clip (2 people, 4 exo cameras, 4 frames, ``tiny`` images) is synthesized once per
module; the determinism test synthesizes it a second time.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from eh_core.cameras import PosedCamera
from eh_core.cameras.readers import aria_cameras_from_online_calibration
from eh_core.capture import (
    MPS_CAMERA_LABELS,
    CaptureFormatError,
    read_aria_calibs,
    read_manifest,
    read_mps_online_calibration,
    read_mps_trajectory,
)
from eh_core.capture.estimates import read_detections, read_keypoints2d
from eh_core.capture.groundtruth import read_ground_truth
from eh_core.synth import synthesize
from eh_core.synth import capture as capture_module
from eh_core.synth.people import rebuild_vertices, simulate_people
from eh_core.synth.render import Renderer, camera_rays
from eh_core.cameras.transforms import invert_rigid
from eh_core.synth.rig import SIZE_PRESETS
from eh_core.synth.scene import build_scene

TINY = dict(scene="tagging", seed=3, frames=4, people=2, exo=4, size="tiny")


@pytest.fixture(scope="module")
def clip(tmp_path_factory) -> Path:
    return synthesize(tmp_path_factory.mktemp("synth") / "tiny_tagging", **TINY)


@pytest.fixture(scope="module")
def gt(clip):
    return read_ground_truth(clip)


@pytest.fixture(scope="module")
def bodies(gt) -> dict[int, np.ndarray]:
    """(T, V, 3) world vertices per person, rebuilt from the stored body parameters only."""
    out = {}
    for pid in gt.persons.person_id:
        rows = np.flatnonzero(gt.body_params.person_id == pid)
        rows = rows[np.argsort(gt.body_params.frame[rows])]
        out[int(pid)] = rebuild_vertices(
            gt.persons.phenotype_dict(int(pid)), gt.body_params.pose[rows], gt.body_params.root[rows]
        )
    return out


def _camera(gt, view: str, frame: int) -> PosedCamera:
    return PosedCamera(gt.cameras.camera_model(view), invert_rigid(gt.T_world_cam(view, frame)))


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    w = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    h = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = w * h
    return inter / ((a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter)


def _hash_tree(root: Path) -> dict[str, str]:
    return {
        p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


# --------------------------------------------------------------------------- layout


def test_manifest_reads_the_clip(clip):
    manifest = read_manifest(clip)
    preset = SIZE_PRESETS["tiny"]
    assert manifest.exo_cameras == ["cam01", "cam02", "cam03", "cam04"]
    assert manifest.ego_devices == ["aria01", "aria02"]
    assert manifest.frames == [1, 2, 3, 4]
    assert manifest.fps == 20.0
    assert manifest.wearers == {"aria01": 0, "aria02": 1}
    assert manifest.has_mps == ["aria01", "aria02"]
    assert manifest.has_gt and not manifest.has_colmap
    assert manifest.scene == "tagging" and manifest.split == "train"
    assert set(manifest.simulated) >= {"images", "detections", "keypoints2d"}
    sizes = {str(v): (int(w), int(h)) for v, w, h in zip(manifest.view, manifest.width, manifest.height)}
    assert sizes["cam01"] == (preset.exo_width, preset.exo_height)
    assert sizes["aria01/rgb"] == (preset.rgb_size, preset.rgb_size)
    assert sizes["aria02/left"] == preset.slam_size
    assert np.all(manifest.num_images == 4)
    meta = json.loads((clip / "metadata.json").read_text())
    assert meta["generator"]["arguments"] == {**TINY, "split": "train"}
    assert "time" not in json.dumps(meta).lower()  # no wall-clock times (determinism)


def test_same_arguments_same_bytes(clip, tmp_path):
    again = synthesize(tmp_path / clip.name, **TINY)
    first, second = _hash_tree(clip), _hash_tree(again)
    # images (4 exo + 2 x 3 ego, 4 frames), calibs, intrinsics.json, MPS files, gt/, estimates/,
    # metadata.json
    assert len(first) == 4 * 4 + 2 * 3 * 4 + 2 * 4 + 4 + 2 * 2 + 10 + 2 + 1
    assert first.keys() == second.keys()
    differing = [k for k in first if first[k] != second[k]]
    assert not differing, f"files differ between two runs with the same arguments: {differing[:5]}"


def test_failed_synthesis_leaves_nothing_behind(tmp_path, monkeypatch):
    motions = simulate_people("tagging", 2, 1, 20.0, seed=5)

    def broken(*args, **kwargs):
        raise RuntimeError("disk full")

    monkeypatch.setattr(capture_module, "write_json", broken)
    with pytest.raises(RuntimeError, match="disk full"):
        capture_module.write_capture(tmp_path / "clip", "tagging", 5, motions, exo=4, size="tiny")
    assert list(tmp_path.iterdir()) == []  # neither the clip nor a staging folder


@pytest.mark.parametrize(
    "change, message",
    [
        (dict(scene="curling"), "unknown scene"),
        (dict(people=5), "people must be 2-4"),
        (dict(exo=3), "exo must be 4-15"),
        (dict(size="huge"), "unknown size preset"),
        (dict(split="val"), "split must be one of"),
        (dict(frames=0), "frames must be >= 1"),
    ],
)
def test_bad_arguments_are_refused(tmp_path, change, message):
    with pytest.raises(ValueError, match=message):
        synthesize(tmp_path / "clip", **{**TINY, **change})
    assert not (tmp_path / "clip").exists()


def test_ground_truth_reader_names_the_bad_file(clip, tmp_path):
    with pytest.raises(CaptureFormatError, match="no ground truth folder"):
        read_ground_truth(tmp_path)
    broken = tmp_path / "copy"
    (broken / "gt").mkdir(parents=True)
    for f in (clip / "gt").iterdir():
        (broken / "gt" / f.name).write_bytes(f.read_bytes())
    (broken / "gt" / "boxes2d.parquet").write_bytes(b"not parquet")
    with pytest.raises(CaptureFormatError, match="boxes2d.parquet"):
        read_ground_truth(broken)


# --------------------------------------------------------------------------- ground truth vs renders


def test_ground_truth_tables_fit_together(gt):
    T, P = 4, 2
    assert gt.joints3d_array().shape == (T, P, 17, 3)
    assert np.isfinite(gt.joints3d_array()).all()
    assert gt.ego_poses.num_rows == 2 * 3 * T  # 2 devices x 3 streams x 4 frames
    assert gt.device_poses.num_rows == 2 * T
    assert list(gt.persons.device) == ["aria01", "aria02"]
    # The wearer is never annotated in the views of their own glasses.
    for device, pid in zip(gt.persons.device, gt.persons.person_id):
        own = np.char.startswith(gt.boxes2d.view.astype(str), device + "/") & (gt.boxes2d.person_id == pid)
        assert not own.any()
    # joints2d rows are aligned with boxes2d rows.
    for name in ("view", "frame", "person_id"):
        assert np.array_equal(getattr(gt.boxes2d, name), getattr(gt.joints2d, name))


def test_body_parameters_rebuild_the_meshes_the_boxes_come_from(gt, bodies):
    # box_full is the box of the projected mesh vertices: rebuilding the mesh from the stored
    # phenotype + pose + root and projecting it with the stored camera must give it again.
    # Tolerance 1e-3 px: the boxes are stored as float32 (~1e-5 relative at 200 px).
    checked = 0
    for i in range(gt.boxes2d.num_rows):
        view, frame, pid = str(gt.boxes2d.view[i]), int(gt.boxes2d.frame[i]), int(gt.boxes2d.person_id[i])
        pix = _camera(gt, view, frame).world_to_pixel(bodies[pid][frame - 1])
        pix = pix[np.isfinite(pix[:, 0])]
        box = np.array([*pix.min(axis=0), *pix.max(axis=0)])
        np.testing.assert_allclose(gt.boxes2d.box_full[i], box, atol=1e-3)
        checked += 1
    assert checked > 20


def test_projected_joints_of_visible_people_fall_inside_their_boxes(gt):
    j2d = gt.joints2d
    joints3d = gt.joints3d_array()
    inside_checks = 0
    for i in range(j2d.num_rows):
        view, frame, pid = str(j2d.view[i]), int(j2d.frame[i]), int(j2d.person_id[i])
        projected = _camera(gt, view, frame).world_to_pixel(joints3d[frame - 1, pid])
        # The stored 2D joints are the stored 3D joints through the stored camera (float64).
        np.testing.assert_allclose(j2d.joints[i], projected, atol=1e-6, equal_nan=True)
        visible = j2d.visible[i]
        if not visible.any():
            continue
        # A visible joint lands on the person's own silhouette (or just beside a thin limb's
        # pixels): inside the silhouette box grown by 1 pixel (rounding to the pixel whose
        # depth was tested moves it by at most half a pixel; thin wrists/ankles up to one).
        box = gt.boxes2d.box_visible[i]
        pts = j2d.joints[i][visible]
        assert np.all(pts[:, 0] >= box[0] - 1) and np.all(pts[:, 0] <= box[2] + 1), (view, frame, pid)
        assert np.all(pts[:, 1] >= box[1] - 1) and np.all(pts[:, 1] <= box[3] + 1), (view, frame, pid)
        # Every joint in the image lies inside the amodal box of the body's vertices (joints
        # sit inside the body); 1 px for nose/eye/ear keypoints placed on the skin itself.
        full = gt.boxes2d.box_full[i]
        pts = j2d.joints[i][j2d.in_image[i]]
        assert np.all(pts >= full[:2] - 1) and np.all(pts <= full[2:] + 1), (view, frame, pid)
        inside_checks += int(visible.sum())
    assert inside_checks > 100


def test_rendered_silhouettes_agree_with_the_boxes(clip, gt, bodies):
    # Render every annotated person alone (from the rebuilt mesh) and compare: its silhouette box
    # must match the amodal vertex box (IoU), and the occluded silhouette of the capture must lie
    # inside it.
    renderer = Renderer(build_scene("tagging", TINY["seed"], capture_module.SCENE_CONFIG))
    faces = gt.mesh_faces.faces
    rays_cache: dict[str, object] = {}
    ious = []
    for i in range(gt.boxes2d.num_rows):
        view, frame, pid = str(gt.boxes2d.view[i]), int(gt.boxes2d.frame[i]), int(gt.boxes2d.person_id[i])
        camera = _camera(gt, view, frame)
        if view not in rays_cache:
            rays_cache[view] = camera_rays(camera.model)
        rays = rays_cache[view]
        verts = bodies[pid][frame - 1]
        alone = Renderer.people_frame([verts], faces, [np.ones((len(verts), 3), np.float32)],
                                      [np.zeros(len(faces), bool)])
        owner = renderer.render(rays, camera.T_world_cam, alone).owner
        ys, xs = np.nonzero(owner == 0)
        if gt.boxes2d.visible_pixels[i] == 0:
            continue
        assert xs.size >= gt.boxes2d.visible_pixels[i]  # occlusion only removes pixels
        alone_box = np.array([xs.min() - 0.5, ys.min() - 0.5, xs.max() + 0.5, ys.max() + 0.5])
        assert np.all(gt.boxes2d.box_visible[i][:2] >= alone_box[:2])
        assert np.all(gt.boxes2d.box_visible[i][2:] <= alone_box[2:])
        full = gt.boxes2d.box_full[i].astype(np.float64)
        if not gt.boxes2d.truncated[i] and full[3] - full[1] >= 15:
            ious.append(_iou(alone_box, full))
    # The silhouette covers the pixel centres inside the mesh, the vertex box is continuous: each
    # edge may differ by up to one pixel, an IoU of >= 0.8 for boxes 15+ px tall (0.9 typical).
    assert len(ious) >= 5
    assert min(ious) >= 0.8, sorted(ious)[:5]
    assert np.median(ious) >= 0.9


def _image_path(clip: Path, view: str, frame: int) -> Path:
    if "/" in view:
        device, stream = view.split("/")
        return clip / "ego" / device / "images" / stream / f"{frame:05d}.jpg"
    return clip / "exo" / view / "images" / f"{frame:05d}.jpg"


def _far_from_people(person_free: np.ndarray, block: int) -> np.ndarray:
    """Pixels whose JPEG block and the blocks around it hold no person pixel (chroma
    upsampling in the decoder reads the neighbouring blocks)."""
    h, w = person_free.shape
    bh, bw = -(-h // block), -(-w // block)
    padded = np.ones((bh * block, bw * block), bool)
    padded[:h, :w] = person_free
    free = padded.reshape(bh, block, bw, block).all(axis=(1, 3))
    free = cv2.erode(free.astype(np.uint8), np.ones((3, 3), np.uint8), borderType=cv2.BORDER_REPLICATE) > 0
    return np.kron(free, np.ones((block, block), bool))[:h, :w]


def test_images_are_the_static_set_where_no_person_is(clip, gt, bodies):
    # Away from every person, the JPEG holds exactly the static scene rendered again from the
    # ground-truth camera and exposure and encoded the same way: JPEG codes each block on its
    # own, so blocks without people must decode to identical pixels. Any error in the stored
    # lens, pose or exposure changes them. Inside a visible person's box the image differs.
    renderer = Renderer(build_scene("tagging", TINY["seed"], capture_module.SCENE_CONFIG))
    quality = SIZE_PRESETS["tiny"].jpeg_quality
    checked_pixels = checked_people = 0
    for view in ("cam01", "cam02", "cam03", "cam04", "aria01/rgb", "aria02/rgb", "aria02/left"):
        grey = view.endswith(("left", "right"))
        exposure = float(gt.cameras.exposure[gt.cameras.index(view)])
        for frame in (1, 4):
            camera = _camera(gt, view, frame)
            person_free = np.ones((camera.height, camera.width), bool)
            for verts in bodies.values():  # every body, the wearer's own included
                pix = camera.world_to_pixel(verts[frame - 1])
                if not np.isfinite(pix[:, 0]).all():
                    person_free[:] = False  # crosses the camera plane: could be anywhere
                    break
                x0, y0 = np.floor(pix.min(axis=0)).astype(int) - 2
                x1, y1 = np.ceil(pix.max(axis=0)).astype(int) + 3
                person_free[max(y0, 0): max(y1, 0), max(x0, 0): max(x1, 0)] = False
            compare = _far_from_people(person_free, 8 if grey else 16)  # MCU: 8 grey, 16 colour 4:2:0
            if compare.sum() < 500:
                continue
            static = renderer.render(camera_rays(camera.model), camera.T_world_cam, None,
                                     gain=exposure, grey=grey).image
            bgr = static if grey else cv2.cvtColor(static, cv2.COLOR_RGB2BGR)
            _, data = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, quality])
            expected = cv2.imdecode(data, cv2.IMREAD_UNCHANGED).astype(np.int16)
            image = cv2.imread(str(_image_path(clip, view, frame)), cv2.IMREAD_UNCHANGED).astype(np.int16)
            np.testing.assert_array_equal(image[compare], expected[compare], err_msg=f"{view} frame {frame}")
            checked_pixels += int(compare.sum())
            diff = np.abs(image - expected).astype(np.float64)
            rows = np.flatnonzero((gt.boxes2d.view == view) & (gt.boxes2d.frame == frame))
            for r in rows:
                if gt.boxes2d.visible_pixels[r] >= 40 and gt.boxes2d.visible_fraction[r] > 0.5:
                    x0, y0, x1, y1 = (gt.boxes2d.box_visible[r] + 0.5).astype(int)
                    # A person is not the background: tens of levels apart on average.
                    assert diff[y0:y1, x0:x1].mean() > 8.0, (view, frame, r)
                    checked_people += 1
    assert checked_pixels > 20000 and checked_people >= 2


# --------------------------------------------------------------------------- Aria files vs truth


def test_vio_trajectory_mapped_by_the_true_alignment_is_the_true_device_pose(clip, gt):
    for device in gt.devices.device:
        device = str(device)
        trajectory = read_mps_trajectory(clip / "ego" / device / "mps" / "closed_loop_trajectory.csv")
        rows = np.flatnonzero(gt.device_poses.device == device)
        rows = rows[np.argsort(gt.device_poses.frame[rows])]
        T_true = gt.device_poses.T_world_device[rows]
        T_drift = gt.device_poses.T_drift[rows]
        T_world_vio = gt.T_world_vio(device)
        assert trajectory.T_world_device.shape == T_true.shape
        # Undoing the recorded drift gives the truth to the file's precision (positions %.6f,
        # quaternions %.9f): 1e-5 m, 1e-6 in rotation-matrix entries.
        exact = T_world_vio @ invert_rigid(T_drift) @ trajectory.T_world_device
        np.testing.assert_allclose(exact[:, :3, 3], T_true[:, :3, 3], atol=1e-5)
        np.testing.assert_allclose(exact[:, :3, :3], T_true[:, :3, :3], atol=1e-6)
        # With the drift left in, the VIO is still within its random walk: 4 frames = 0.15 s at
        # 2 mm/sqrt(s) is ~1 mm (5 sigma: 4 mm), plus 0.01 deg/sqrt(s) of yaw at < 5 m lever arm
        # (< 0.1 mm). 1 cm / 0.05 deg tolerances.
        mapped = T_world_vio @ trajectory.T_world_device
        assert np.abs(mapped[:, :3, 3] - T_true[:, :3, 3]).max() < 0.01
        cos = (np.trace(np.swapaxes(mapped[:, :3, :3], 1, 2) @ T_true[:, :3, :3], axis1=1, axis2=2) - 1) / 2
        assert np.degrees(np.arccos(np.clip(cos, -1, 1))).max() < 0.05
        # The VIO world is another frame than the true world (random yaw and origin).
        assert not np.allclose(T_world_vio, np.eye(4), atol=0.05)


def test_calib_files_are_the_true_cameras_in_the_vio_world(clip, gt):
    for device in gt.devices.device:
        device = str(device)
        series = read_aria_calibs(clip / "ego" / device)
        rows = np.flatnonzero(gt.device_poses.device == device)
        rows = rows[np.argsort(gt.device_poses.frame[rows])]
        T_drift = gt.device_poses.T_drift[rows]
        T_world_head = gt.device_poses.T_world_head[rows]
        for stream in ("rgb", "left", "right"):
            view = f"{device}/{stream}"
            # Intrinsics are the stored camera's (COLMAP's f, f, cu+0.5, cv+0.5 -> Aria's 15);
            # 1e-12: the +-0.5 pixel-convention shift may round the last bit.
            model = gt.cameras.camera_model(view)
            np.testing.assert_allclose(series.intrinsics[stream], np.tile(model.params, (4, 1)), rtol=0, atol=1e-12)
            for k, frame in enumerate(series.frames):
                T_world_cam = gt.T_world_vio(device) @ invert_rigid(T_drift[k]) @ invert_rigid(series.T_cam_world[stream][k])
                np.testing.assert_allclose(T_world_cam, gt.T_world_cam(view, int(frame)), atol=1e-9)
        # The rgb camera looks exactly along the wearer's gaze (head z axis).
        for k, frame in enumerate(series.frames):
            axis = gt.T_world_cam(f"{device}/rgb", int(frame))[:3, 2]
            assert axis @ T_world_head[k, :3, 2] > np.cos(1e-6)


def test_online_calibration_holds_the_written_cameras(clip, gt):
    for device in gt.devices.device:
        device = str(device)
        records = read_mps_online_calibration(clip / "ego" / device / "mps" / "online_calibration.jsonl")
        assert len(records) == 4
        for record in records:
            cameras = aria_cameras_from_online_calibration(record)
            for stream in ("rgb", "left", "right"):
                model, T_device_camera = cameras[MPS_CAMERA_LABELS[stream]]
                view = f"{device}/{stream}"
                i = gt.cameras.index(view)
                # JSON keeps floats exactly (shortest repr); 1e-12 for the +-0.5 pixel shift of
                # the COLMAP parameters in gt/.
                np.testing.assert_allclose(model.params, gt.cameras.camera_model(view).params, rtol=0, atol=1e-12)
                # Quaternion round trip through JSON floats: 1e-12.
                np.testing.assert_allclose(T_device_camera, gt.cameras.T_device_cam[i], atol=1e-12)


def test_estimates_are_labelled_simulated_and_cover_the_visible_people(clip, gt):
    detections, keypoints = read_detections(clip), read_keypoints2d(clip)
    assert detections.simulated and keypoints.simulated
    assert detections.source == "simulated"
    assert detections.parameters["p_detect"] == pytest.approx(0.97)
    visible_rows = int((gt.boxes2d.visible_pixels > 0).sum())
    assert keypoints.num_rows == visible_rows
    assert keypoints.keypoints.shape == (visible_rows, 17, 3)
    assert np.all((keypoints.keypoints[..., 2] >= 0) & (keypoints.keypoints[..., 2] <= 1))
    assert detections.num_rows > 0.5 * visible_rows  # most visible people are detected
    assert set(detections.view) <= set(gt.cameras.view)


# --------------------------------------------------------------------------- committed sample clips

SAMPLES = Path(__file__).resolve().parents[2] / "data_samples"


@pytest.mark.parametrize(
    "name, scene, split, layout",
    [("tagging_s01", "tagging", "train", "release"), ("fencing_s02", "fencing", "test", "ours")],
)
def test_committed_sample_clips_meet_their_spec(name, scene, split, layout):
    """One sample clip in each layout (docs/capture-format.md): tagging_s01 as the release is laid
    out (upright Aria images, COLMAP model, alignment files, processed_data, sequence YAML),
    fencing_s02 in ours (sensor-oriented images, MPS)."""
    clip = SAMPLES / name
    manifest = read_manifest(clip)
    assert (manifest.clip, manifest.scene, manifest.split) == (name, scene, split)
    assert len(manifest.ego_devices) >= 3 and len(manifest.exo_cameras) >= 6
    assert len(manifest.frames) >= 60 and manifest.has_gt
    if layout == "release":
        assert manifest.aria_orientation == "upright" and manifest.has_mps == [] and manifest.has_colmap
        assert (clip / "processed_data").is_dir() and (clip / f"{name}.yaml").is_file()
        assert (clip / "colmap" / "workplace" / "colmap_from_aria_transforms.pkl").is_file()
    else:
        assert manifest.aria_orientation == "sensor" and manifest.has_mps == manifest.ego_devices
    meta = json.loads((clip / "metadata.json").read_text())
    assert meta["generator"]["arguments"].get("layout", "ours") == layout
    # Made by `eh synth` with the arguments recorded in docs/synth.md and data_samples/README.md.
    assert meta["generator"]["arguments"]["size"] == "sample"
    assert meta["generator"]["arguments"]["seed"] == int(name[-2:])
    gt = read_ground_truth(clip)
    assert gt.joints3d_array().shape == (len(manifest.frames), len(manifest.ego_devices), 17, 3)


def test_committed_sample_clips_fit_the_size_budget():
    total = sum(p.stat().st_size for p in SAMPLES.rglob("*") if p.is_file())
    assert total <= 40 * 1024**2, f"data_samples/ holds {total / 1024**2:.1f} MB (budget 40 MB)"
