"""Synthetic clips with ground truth for the camera-pose tests (core and asset): the clip
itself and a solved COLMAP text model made from its gt/ (as SfM would give one). A plain helper
module (tests/ is on sys.path through conftest.py), so that no test file imports another."""

from __future__ import annotations

import atexit
import functools
import shutil
import tempfile
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from eh_core.calibration.alignment import Similarity
from eh_core.cameras.transforms import invert_rigid
from eh_core.capture import ColmapCamera, ColmapImage, ColmapModel, ColmapPoint3D, write_colmap_text
from eh_core.capture.groundtruth import read_ground_truth
from eh_core.synth import synthesize

SAMPLE = Path(__file__).resolve().parents[1] / "data_samples" / "tagging_s01"

S_RANDOM = Similarity(0.37, Rotation.from_euler("xyz", [20, -35, 110], degrees=True).as_matrix(),
                      np.array([3.0, -1.0, 7.0]))
"""An arbitrary similarity frame for a made-up SfM model."""


@functools.cache
def synthetic_clip_dir() -> Path:
    """A synthetic clip with gt/: the committed sample clip, else a tiny one made once per test
    session (~25 s; cached here because the asset tests share it), removed at exit."""
    if (SAMPLE / "gt" / "cameras.parquet").is_file():
        return SAMPLE
    folder = Path(tempfile.mkdtemp(prefix="eh-camera-poses-"))
    atexit.register(shutil.rmtree, folder, ignore_errors=True)
    return synthesize(folder / "tiny", "tagging", 0, frames=20, people=2, exo=4, size="tiny")


@functools.cache
def mps_clip_dir() -> Path:
    """A synthetic clip in our layout, with MPS output (tagging_s01 is in the release layout,
    which has none): the tiny clip of ``synthetic_clip_dir``'s fallback, made once per session."""
    folder = Path(tempfile.mkdtemp(prefix="eh-camera-poses-mps-"))
    atexit.register(shutil.rmtree, folder, ignore_errors=True)
    return synthesize(folder / "tiny", "tagging", 0, frames=20, people=2, exo=4, size="tiny")


def workplace_from_gt(clip: Path, out: Path, S_sfm_world: Similarity, drop: tuple[str, ...] = (),
                      ego_step: int = 2, floor_points: int = 400, seed: int = 0) -> Path:
    """A COLMAP text model made from gt/ in an arbitrary similarity frame (as SfM would give):
    every exo camera, every ``ego_step``-th RGB frame, floor points (1 cm noise) and clutter."""
    gt = read_ground_truth(clip)
    rng = np.random.default_rng(seed)
    cameras, images = {}, {}
    for i, view in enumerate(gt.cameras.view):
        view = str(view)
        if view in drop or not (gt.cameras.kind[i] == "exo" or view.endswith("/rgb")):
            continue
        cid = len(cameras) + 1
        cameras[cid] = ColmapCamera(cid, str(gt.cameras.model[i]), int(gt.cameras.width[i]),
                                    int(gt.cameras.height[i]), gt.cameras.camera_params(view))
        frames = [None] if gt.cameras.kind[i] == "exo" else gt.frames[::ego_step]
        for f in frames:
            T_world_cam = gt.T_world_cam(view, int(f) if f is not None else 1)
            T_cam_sfm = S_sfm_world.apply_to_poses(invert_rigid(T_world_cam))
            name = f"{view}/{int(f if f is not None else gt.frames[0]):05d}.jpg"
            images[len(images) + 1] = ColmapImage.from_pose(len(images) + 1, T_cam_sfm, cid, name)
    floor = np.c_[rng.uniform(-5, 5, (floor_points, 2)), rng.normal(0, 0.01, floor_points)]
    clutter = rng.uniform([-5, -5, 0.3], [5, 5, 3.0], (floor_points // 3, 3))
    pts = S_sfm_world.apply(np.r_[floor, clutter])
    points = {k + 1: ColmapPoint3D(k + 1, p, np.array([128, 128, 128], np.uint8), 0.5) for k, p in enumerate(pts)}
    return write_colmap_text(ColmapModel(cameras, images, points), out)
