"""``synthesize``: one complete synthetic capture (images, Aria VIO, estimates, ground truth).

Stages (timed in ``CaptureStats.seconds``, printed by ``benchmarks/synth_clips.py``):
  people    the people simulator (``eh_core.synth.people``: Anny bodies and motion)
  setup     static scene textures, cameras, per-camera rays, static hits of the exo cameras
  render    per frame: the people's ray-casting scene, every view rendered and annotated
  encode    JPEG encoding and image files
  vio       simulated VIO, per-frame calib files, MPS trajectory and online calibration
  tables    estimators, ground truth and estimate Parquet files, metadata.json
"""

from __future__ import annotations

import contextlib
import dataclasses
import importlib.metadata
import time
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np

from eh_core.cameras import PosedCamera
from eh_core.cameras.readers import camera_to_colmap
from eh_core.cameras.transforms import invert_rigid
from eh_core.capture.estimates import write_estimates
from eh_core.capture.groundtruth import (
    GroundTruth,
    GTBodyParams,
    GTBoxes2D,
    GTCameras,
    GTDevicePoses,
    GTDevices,
    GTEgoPoses,
    GTJoints2D,
    GTJoints3D,
    GTMeshFaces,
    GTPersons,
    write_ground_truth,
)
from eh_core.capture.layout import METADATA_FORMAT, METADATA_VERSION, SPLITS, slugify
from eh_core.synth.annotate import JOINT_DEPTH_TOLERANCE_M, annotate_view, box_corners, project_people
from eh_core.synth.appearance import dress
from eh_core.synth.estimators import (
    DetectorParams,
    KeypointParams,
    simulate_detections,
    simulate_keypoints,
)
from eh_core.synth.release_layout import LAYOUTS, upright_ground_truth, write_release_files
from eh_core.synth.render import Renderer, camera_rays
from eh_core.synth.rig import ARIA_STREAMS, aria_rig, place_exo_cameras, size_preset
from eh_core.synth.scene import SceneSettings, build_scene
from eh_core.synth.vio import VioParams, simulate_vio
from eh_core.synth.writer import (
    ego_image_path,
    exo_image_path,
    staged_capture,
    write_aria_device,
    write_exo_intrinsics,
    write_jpeg,
    write_json,
)

FPS = 20.0  # EgoHumans: every stream synchronized at 20 fps
AREA_SIZE_M = 8.0  # the play area, +-4 m around the origin
SCENE_CONFIG = SceneSettings(half_width_m=AREA_SIZE_M / 2 + 3.0)  # walls 3 m beyond the play area
SIMULATED = ["images", "vio", "detections", "keypoints2d"]
_VERSIONED_PACKAGES = ("anny", "embreex", "numpy", "opencv-python-headless", "pyarrow", "trimesh")


@dataclasses.dataclass
class CaptureStats:
    """What one synthesis took: wall and CPU seconds per stage, images and bytes written."""

    seconds: dict = dataclasses.field(default_factory=dict)
    cpu_seconds: dict = dataclasses.field(default_factory=dict)
    image_bytes: int = 0
    images: int = 0
    rays: int = 0

    @contextlib.contextmanager
    def stage(self, name: str) -> Iterator[None]:
        """Add the wall and CPU time of the block to stage ``name``."""
        wall, cpu = time.perf_counter(), time.process_time()
        try:
            yield
        finally:
            self.seconds[name] = self.seconds.get(name, 0.0) + time.perf_counter() - wall
            self.cpu_seconds[name] = self.cpu_seconds.get(name, 0.0) + time.process_time() - cpu


@dataclasses.dataclass(frozen=True)
class _View:
    """One camera stream to render every frame."""

    name: str  # view id: cam01 | aria01/rgb
    device: str
    kind: str  # exo | ego
    stream: str  # "" | rgb | left | right
    model: object
    rays: object
    gain: float  # exposure of this camera (auto-exposure differs between cameras)
    T_world_cam: np.ndarray | None = None  # exo: fixed pose
    static: object = None  # exo: the static set's hits, cast once
    wearer: int | None = None  # ego: index of the person wearing the glasses

    @property
    def grey(self) -> bool:
        return self.stream in ("left", "right")


def synthesize(
    out_dir: Path,
    scene: str,
    seed: int,
    frames: int = 60,
    people: int = 3,
    exo: int = 6,
    size: str = "sample",
    split: str = "train",
    layout: str = "ours",
) -> Path:
    """Write a synthetic capture to ``out_dir`` (replaced if present); returns its path.

    Deterministic: the same arguments give the same bytes. ``scene`` is one of
    ``eh_core.synth.people.SCENES``; 2-4 ``people`` (each wears Aria glasses), 4-15 ``exo``
    cameras, ``size`` a preset of ``eh_core.synth.rig.SIZE_PRESETS``, ``split`` train | test.
    ``layout``: ``ours`` (sensor-oriented Aria images, MPS, exo intrinsics) or ``release`` (the
    EgoHumans release's layout: ``eh_core.synth.release_layout``).
    """
    from eh_core.synth.people import SCENES, simulate_people

    if scene not in SCENES:
        raise ValueError(f"unknown scene {scene!r}; expected one of {SCENES}")
    _check_arguments(frames, people, exo, size, split)
    if layout not in LAYOUTS:
        raise ValueError(f"layout must be one of {LAYOUTS}, got {layout!r}")
    stats = CaptureStats()
    with stats.stage("people"):
        motions = simulate_people(scene, people, frames, FPS, seed, area_size_m=AREA_SIZE_M)
    arguments = dict(scene=scene, seed=seed, frames=frames, people=people, exo=exo, size=size, split=split)
    if layout != "ours":  # the arguments of our-layout clips stay as they were (same bytes)
        arguments["layout"] = layout
    return write_capture(out_dir, scene, seed, motions, exo=exo, size=size, split=split,
                         arguments=arguments, stats=stats, layout=layout)


def _check_arguments(frames: int, people: int, exo: int, size: str, split: str) -> None:
    if frames < 1:
        raise ValueError(f"frames must be >= 1, got {frames}")
    if not 2 <= people <= 4:
        raise ValueError(f"people must be 2-4 (EgoHumans clips hold 2-4 wearers), got {people}")
    if not 4 <= exo <= 15:
        raise ValueError(f"exo must be 4-15 cameras, got {exo}")
    size_preset(size)
    if split not in SPLITS:
        raise ValueError(f"split must be one of {SPLITS}, got {split!r}")


def write_capture(
    out_dir: Path,
    scene: str,
    seed: int,
    motions: Sequence,
    *,
    exo: int,
    size: str,
    split: str = "train",
    arguments: dict | None = None,
    stats: CaptureStats | None = None,
    detector: DetectorParams = DetectorParams(),
    keypoints: KeypointParams = KeypointParams(),
    vio: VioParams = VioParams(),
    layout: str = "ours",
) -> Path:
    """Render and write a capture of the given people (``PersonMotion`` records, any source)."""
    release = layout == "release"
    stats = stats if stats is not None else CaptureStats()
    num_frames = len(motions[0].vertices)
    _check_arguments(num_frames, len(motions), exo, size, split)
    preset = size_preset(size)
    frames = list(range(1, num_frames + 1))  # 1-based frame files, as in the release
    timestamps_us = np.round(np.arange(num_frames) * 1e6 / FPS).astype(np.int64)
    faces = np.asarray(motions[0].faces, dtype=np.int32)
    # Independent streams per purpose, so changing one stage never shifts another's draws.
    gain_seq, vio_seq, det_seq, kp_seq, dress_seq = np.random.SeedSequence([seed, 0xCA97]).spawn(5)
    gain_rng, det_rng, kp_rng = (np.random.default_rng(s) for s in (gain_seq, det_seq, kp_seq))

    with staged_capture(out_dir) as root:
        with stats.stage("setup"):
            static_scene = build_scene(scene, seed, SCENE_CONFIG)
            renderer = Renderer(static_scene)
            exo_cams = place_exo_cameras(exo, seed, preset, AREA_SIZE_M, static_scene.config.half_width_m)
            rigs = [aria_rig(m.person_id, seed, preset) for m in motions]
            looks = [
                dress(m.vertices[0], m.joints[0], m.T_world_head[0], faces, np.random.default_rng(r),
                      m.person_id, len(motions))
                for m, r in zip(motions, dress_seq.spawn(len(motions)))
            ]
            views = _views(renderer, exo_cams, rigs, gain_rng)
            for cam in exo_cams:
                if not release:  # the release has no exo intrinsics files
                    write_exo_intrinsics(root, cam.name, cam.model)

        rows, ego_pose_rows = _render_frames(root, renderer, views, rigs, motions, looks, faces, frames,
                                             preset.jpeg_quality, stats, upright=release)

        with stats.stage("vio"):
            vio_tracks = []
            for rig, motion, seq in zip(rigs, motions, vio_seq.spawn(len(rigs))):
                T_world_device = rig.T_world_device(np.asarray(motion.T_world_head, dtype=np.float64))
                track = simulate_vio(T_world_device, FPS, np.random.default_rng(seq), vio)
                write_aria_device(root, rig, frames, timestamps_us, track.T_vio_device, mps=not release)
                vio_tracks.append((T_world_device, track))

        with stats.stage("tables"):
            gt = _ground_truth(views, rigs, motions, looks, faces, frames, timestamps_us,
                               ego_pose_rows, vio_tracks, rows, vio)
            if release:
                gt = upright_ground_truth(gt)
                write_release_files(root, gt, slugify(Path(out_dir).name), seed)
            write_ground_truth(root, gt)
            view_sizes = {str(v): (int(w), int(h)) for v, w, h in zip(gt.cameras.view, gt.cameras.width,
                                                                      gt.cameras.height)}
            detections, _ = simulate_detections(gt.boxes2d, view_sizes, frames, det_rng, detector)
            kps, _ = simulate_keypoints(gt.boxes2d, gt.joints2d, kp_rng, keypoints)
            write_estimates(root, detections, kps)
            meta = _metadata(out_dir, scene, split, rigs, motions, preset, arguments, detector, keypoints, vio)
            if release:
                meta["aria_orientation"] = "upright"
            write_json(root / "metadata.json", meta)
    return Path(out_dir)


def _views(renderer: Renderer, exo_cams, rigs, gain_rng: np.random.Generator) -> list[_View]:
    """Every stream: exo cameras first (with their static hits cast once), then each device's."""
    views = []
    for cam in exo_cams:
        rays = camera_rays(cam.model)
        gain = float(np.float32(gain_rng.uniform(0.9, 1.1)))  # float32: exactly as the GT stores it
        views.append(_View(cam.name, cam.name, "exo", "", cam.model, rays, gain,
                           T_world_cam=cam.T_world_cam, static=renderer.static_view(rays, cam.T_world_cam)))
    for person, rig in enumerate(rigs):
        gain = float(np.float32(gain_rng.uniform(0.92, 1.08)))
        for stream in ARIA_STREAMS:
            model = rig.models[stream]
            views.append(_View(f"{rig.device}/{stream}", rig.device, "ego", stream, model,
                               camera_rays(model), gain, wearer=person))
    return views


def _render_frames(root, renderer, views, rigs, motions, looks, faces, frames, quality, stats, upright=False):
    """Render, annotate and write every view of every frame.

    Returns the GT 2D rows (dicts, see ``annotate_view``) and the ego camera poses
    ``(view, device, frame, T_world_cam)``.
    """
    rows: list[dict] = []
    ego_pose_rows: list[tuple] = []
    albedo = [lk.albedo for lk in looks]
    head_faces = [lk.head_faces for lk in looks]
    for ti, frame in enumerate(frames):
        with stats.stage("render"):
            verts = [np.asarray(m.vertices[ti]) for m in motions]
            people = renderer.people_frame(verts, faces, albedo, head_faces)
            joints = np.stack([m.joints[ti] for m in motions])
            corners = [box_corners(v) for v in verts]
        for view in views:
            with stats.stage("render"):
                if view.kind == "exo":
                    T_world_cam = view.T_world_cam
                    path = exo_image_path(root, view.name, frame)
                else:
                    T_world_cam = rigs[view.wearer].T_world_cam(view.stream, motions[view.wearer].T_world_head[ti])
                    path = ego_image_path(root, view.device, view.stream, frame)
                    ego_pose_rows.append((view.name, view.device, frame, T_world_cam))
                camera = PosedCamera(view.model, invert_rigid(T_world_cam))
                projected = project_people(camera, verts, corners)
                out = renderer.render(view.rays, T_world_cam, people, static=view.static,
                                      regions=[p.region for p in projected], wearer=view.wearer,
                                      gain=view.gain, grey=view.grey)
                rows += annotate_view(view.name, frame, camera, out, verts, projected, people.normals,
                                      joints, exclude=view.wearer)
                stats.rays += int(view.rays.valid.sum())
            with stats.stage("encode"):
                image = out.image
                if upright and view.kind == "ego":  # the release stores Aria images upright
                    image = np.ascontiguousarray(np.rot90(image, k=-1))  # 90 degrees clockwise
                stats.image_bytes += write_jpeg(path, image, quality)
                stats.images += 1
    return rows, ego_pose_rows


def _metadata(out_dir, scene, split, rigs, motions, preset, arguments, detector, keypoints, vio) -> dict:
    versions = {}
    for package in _VERSIONED_PACKAGES:
        try:
            versions[package] = importlib.metadata.version(package)
        except importlib.metadata.PackageNotFoundError:
            versions[package] = "unknown"
    return {
        "format": METADATA_FORMAT,
        "version": METADATA_VERSION,
        "clip": slugify(Path(out_dir).name),
        "scene": scene,
        "split": split,
        "fps": FPS,
        "wearers": {rig.device: int(m.person_id) for rig, m in zip(rigs, motions)},
        "simulated": SIMULATED,
        "generator": {
            "name": "eh_core.synth.synthesize",
            "arguments": arguments or {},
            "size_preset": dataclasses.asdict(preset),
            "detector": dataclasses.asdict(detector),
            "keypoints2d": dataclasses.asdict(keypoints),
            "vio": dataclasses.asdict(vio),
            "versions": versions,
        },
    }


def _ground_truth(views, rigs, motions, looks, faces, frames, timestamps_us, ego_pose_rows,
                  vio_tracks, rows, vio) -> GroundTruth:
    num_views = len(views)
    params = np.full((num_views, 16), np.nan)
    num_params = np.zeros(num_views, dtype=np.int64)
    model_name, T_device_cam = [], np.tile(np.eye(4), (num_views, 1, 1))
    T_world_cam = np.full((num_views, 4, 4), np.nan)
    for i, view in enumerate(views):
        name, p = camera_to_colmap(view.model)
        model_name.append(name)
        params[i, : len(p)] = p
        num_params[i] = len(p)
        if view.kind == "exo":
            T_world_cam[i] = view.T_world_cam
        else:
            T_device_cam[i] = rigs[view.wearer].T_device_cam[view.stream]
    cameras = GTCameras(
        view=np.array([v.name for v in views]),
        device=np.array([v.device for v in views]),
        kind=np.array([v.kind for v in views]),
        stream=np.array([v.stream for v in views]),
        model=np.array(model_name),
        width=np.array([v.model.width for v in views], dtype=np.int64),
        height=np.array([v.model.height for v in views], dtype=np.int64),
        num_params=num_params,
        params=params,
        T_device_cam=T_device_cam,
        T_world_cam=T_world_cam,
        exposure=np.array([v.gain for v in views], dtype=np.float32),
        fps=FPS,
    )
    ego_poses = GTEgoPoses(
        view=np.array([r[0] for r in ego_pose_rows]),
        device=np.array([r[1] for r in ego_pose_rows]),
        frame=np.array([r[2] for r in ego_pose_rows], dtype=np.int64),
        T_world_cam=np.array([r[3] for r in ego_pose_rows], dtype=np.float64).reshape(-1, 4, 4),
    )
    devices = GTDevices(
        device=np.array([r.device for r in rigs]),
        person_id=np.array([m.person_id for m in motions], dtype=np.int64),
        T_world_vio=np.stack([track.T_world_vio for _, track in vio_tracks]),
        drift_translation_m_per_sqrt_s=vio.translation_m_per_sqrt_s,
        drift_yaw_deg_per_sqrt_s=vio.yaw_deg_per_sqrt_s,
    )
    T = len(frames)
    device_poses = GTDevicePoses(
        device=np.repeat([r.device for r in rigs], T),
        frame=np.tile(np.array(frames, dtype=np.int64), len(rigs)),
        timestamp_s=np.tile(timestamps_us * 1e-6, len(rigs)),
        T_world_device=np.concatenate([Twd for Twd, _ in vio_tracks]),
        T_world_head=np.concatenate([np.asarray(m.T_world_head, dtype=np.float64) for m in motions]),
        T_drift=np.concatenate([track.T_drift for _, track in vio_tracks]),
    )
    keys = sorted(motions[0].phenotype)
    persons = GTPersons(
        person_id=np.array([m.person_id for m in motions], dtype=np.int64),
        device=np.array([r.device for r in rigs]),
        height_m=np.array([m.height_m for m in motions], dtype=np.float64),
        phenotype=np.array([[m.phenotype[k] for k in keys] for m in motions], dtype=np.float64),
        clothing_rgb=np.stack([lk.clothing_rgb for lk in looks]),
        phenotype_keys=keys,
    )
    person_col = np.repeat([m.person_id for m in motions], T).astype(np.int64)
    frame_col = np.tile(np.array(frames, dtype=np.int64), len(motions))
    body = GTBodyParams(
        person_id=person_col,
        frame=frame_col,
        pose=np.concatenate([np.asarray(m.pose, dtype=np.float32) for m in motions]),
        root=np.concatenate([np.asarray(m.root, dtype=np.float64) for m in motions]),
    )
    joints3d = GTJoints3D(
        person_id=person_col,
        frame=frame_col,
        joints=np.concatenate([np.asarray(m.joints, dtype=np.float64) for m in motions]),
    )

    def col(name, dtype=None):
        values = [r[name] for r in rows]
        if dtype is str:
            return np.array(values, dtype=str)
        return np.array(values, dtype=dtype)

    n = len(rows)
    boxes = GTBoxes2D(
        view=col("view", str),
        frame=col("frame", np.int64),
        person_id=col("person_id", np.int64),
        box_visible=col("box_visible", np.float32).reshape(n, 4),
        box_full=col("box_full", np.float32).reshape(n, 4),
        visible_pixels=col("visible_pixels", np.int32),
        visible_fraction=col("visible_fraction", np.float32),
        truncated=col("truncated", bool),
    )
    joints2d = GTJoints2D(
        view=col("view", str),
        frame=col("frame", np.int64),
        person_id=col("person_id", np.int64),
        joints=col("joints", np.float64).reshape(n, 17, 2),
        depth=col("depth", np.float32).reshape(n, 17),
        in_image=col("in_image", bool).reshape(n, 17),
        visible=col("visible", bool).reshape(n, 17),
        joint_depth_tolerance_m=JOINT_DEPTH_TOLERANCE_M,
    )
    mesh_faces = GTMeshFaces(faces=faces, num_vertices=int(np.asarray(motions[0].vertices).shape[1]))
    return GroundTruth(cameras, ego_poses, devices, device_poses, persons, mesh_faces, body,
                       joints3d, boxes, joints2d)
