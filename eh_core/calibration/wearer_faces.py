"""Wearer faces: the Aria wearers' face keypoints, seen in the exo images, as rig BA observations.

Why: the exo cameras' own points (the SfM model's, the floor points) lie at one depth band for
each camera (the far walls, the floor 4-6 m away), and a camera that sees its points at one
depth D can slide sideways by d while turning by d / D with almost no change in its images: on
fencing_s02 the exo centres err 2-10 cm *along the ring* (docs/camera-poses.md, "Third pass").
The wearers walk through the whole ring, 1-9 m from each camera, and their glasses' trajectory
is known metric from VIO: each face keypoint (nose, eyes, ears) is a point rigid to the glasses,
``X(t) = S_world_vio(T_vio_rgb(t) @ offset)`` with one unknown ``offset`` per (wearer, keypoint)
in the RGB camera's frame. A 2D pose estimator sees these points in every exo frame, at every
depth: exactly the depth spread the ambiguity lacks, and a direct tie from every exo camera to
the devices' VIO worlds (the ego cameras), not only through shared scene points.

1. ``associate``: in each exo image of a calibrating frame, every wearer's glasses are projected
   under the current poses; the estimator's skeletons (face keypoints with confidence >=
   ``min_confidence``) are assigned to wearers by the Hungarian method on the distance from the
   projection to the face's mean keypoint, kept when within ``gate_box_fraction`` of the box's
   height and at least ``ambiguity_ratio`` times nearer than any other wearer's projection (two
   wearers in one line of sight are skipped, not guessed).
2. ``fit_offsets``: with the rig held, each wearer's offsets by a robust least-squares fit (the
   rig BA starts near its solution, the first round from the glasses' centre).
3. The observations enter ``rig_ba.bundle_adjust_rig`` (``faces=``), each residual divided by the
   keypoint's expected error, ``noise_scale * k_j * sqrt(box area)`` px (COCO's OKS constants k_j:
   HRNet-class estimators reach OKS ~0.78, ``noise_scale`` 0.5), times the SIFT keypoints' error
   (``SIFT_SIGMA_PX``), so a face keypoint weighs what its error says against a SIFT keypoint.

Pixels: the estimator's keypoints are the project's (pixel (0, 0) = centre of the top-left
pixel); the observations are COLMAP's (+0.5), as every rig BA observation.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Mapping, Sequence

import numpy as np
from scipy.optimize import least_squares, linear_sum_assignment

from eh_core.calibration.alignment import Similarity
from eh_core.camera_poses import STATIC_FRAME
from eh_core.cameras.colmap_lens import ColmapLens
from eh_core.skeleton import expected_keypoint_error_px

FACE_KEYPOINTS = (0, 1, 2, 3, 4)  # COCO-17: nose, left eye, right eye, left ear, right ear
SIFT_SIGMA_PX = 0.3  # the rig BA's SIFT observations' rms on the sample clips (0.29 px)


@dataclasses.dataclass(frozen=True)
class WearerFacesSettings:
    """Settings of :func:`associate` and the residuals' weights (this project's choices)."""

    min_confidence: float = 0.5
    """face keypoints below this confidence (occluded or guessed) are not used."""
    min_face_keypoints: int = 2
    """a skeleton needs this many confident face keypoints to be assigned."""
    gate_box_fraction: float = 0.25
    """a face is a wearer's when its mean keypoint is within this fraction of the box height of
    the glasses' projection (~40 cm at the person: several times the pose error being fixed)."""
    ambiguity_ratio: float = 2.0
    """... and every other wearer's projection is this many times farther away."""
    noise_scale: float = 0.5
    """expected keypoint error = noise_scale * k_j * sqrt(box area) (OKS exp(-0.5^2) = 0.78)."""
    gate_sigmas: float = 4.0
    """the rig BA drops a face observation beyond this many expected errors after its first fit."""


@dataclasses.dataclass(frozen=True)
class FaceObservations:
    """One wearer's face keypoints seen by the exo cameras (K observations).

    cameras     (K,) str   exo camera of each observation
    frame_rows  (K,) int   row of the observation's frame in the device's ``T_vio_cam``
    keypoints   (K,) int   which face keypoint (0..4: nose, eyes, ears)
    uv          (K, 2)     COLMAP pixels
    sigma_px    (K,)       expected error of each observation (px)
    """

    cameras: np.ndarray
    frame_rows: np.ndarray
    keypoints: np.ndarray
    uv: np.ndarray
    sigma_px: np.ndarray

    def __len__(self) -> int:
        return len(self.uv)


@dataclasses.dataclass(frozen=True)
class ExoCamera:
    """An exo camera under the current solution: ``T_cam_world`` (4, 4) rigid and its lens."""

    T_cam_world: np.ndarray
    lens: ColmapLens

    @functools.cached_property
    def model(self):
        """The lens as a projecting camera model, built once (projections run per frame and per fit step)."""
        return self.lens.camera()


@dataclasses.dataclass(frozen=True)
class Skeletons:
    """The estimator's skeletons of the exo views (N rows, ``estimates/keypoints2d.parquet``).

    view (N,) str;  frame (N,) int;  box (N, 4) ``[x0, y0, x1, y1]``;  face (N, 5, 3) ``x, y,
    confidence`` of the face keypoints (the project's pixels)
    """

    view: np.ndarray
    frame: np.ndarray
    box: np.ndarray
    face: np.ndarray

    @classmethod
    def from_keypoints2d(cls, keypoints, views: Sequence[str]) -> "Skeletons":
        """The rows of an ``eh_core.capture.estimates.Keypoints2D`` whose view is in ``views``."""
        keep = np.isin(np.asarray(keypoints.view, dtype=str), list(views))
        return cls(np.asarray(keypoints.view, dtype=str)[keep], np.asarray(keypoints.frame, dtype=np.int64)[keep],
                   np.asarray(keypoints.box, dtype=np.float64).reshape(-1, 4)[keep],
                   np.asarray(keypoints.keypoints, dtype=np.float64).reshape(-1, 17, 3)[keep][:, FACE_KEYPOINTS])


def face_points(T_vio_rgb: np.ndarray, S_world_vio, offsets: np.ndarray) -> np.ndarray:
    """(T, M, 3) world points of ``offsets`` (M, 3), rigid to the RGB camera ``T_vio_rgb`` (T, 4, 4),
    through the device's similarity ``S_world_vio``."""
    X_vio = np.einsum("tij,mj->tmi", T_vio_rgb[:, :3, :3], offsets) + T_vio_rgb[:, None, :3, 3]
    return S_world_vio.apply(X_vio.reshape(-1, 3)).reshape(X_vio.shape)


def _project(camera: ExoCamera, X: np.ndarray) -> np.ndarray:
    """(N, 2) project's pixels of world points (N, 3); NaN behind the camera or off the lens."""
    Xc = X @ camera.T_cam_world[:3, :3].T + camera.T_cam_world[:3, 3]
    uv = camera.model.project(Xc)
    uv[Xc[:, 2] <= 0.05] = np.nan
    return uv


def reprojection_errors(observations: FaceObservations, cameras: Mapping[str, ExoCamera],
                         X: np.ndarray) -> np.ndarray:
    """(K, 2) px: each observation's world point ``X`` (K, 3) projected into its camera, minus the
    observed keypoint (COLMAP pixels, hence the 0.5); NaN where the point left the lens."""
    r = np.empty((len(observations), 2))
    for c in np.unique(observations.cameras):
        idx = observations.cameras == c
        r[idx] = _project(cameras[c], X[idx]) - (observations.uv[idx] - 0.5)
    return r


def expected_error_px(box: np.ndarray, settings: WearerFacesSettings) -> np.ndarray:
    """(N, 5) expected error of each face keypoint of boxes (N, 4): ``noise_scale * k_j * sqrt(area)``."""
    return expected_keypoint_error_px(box, settings.noise_scale)[:, list(FACE_KEYPOINTS)]


def associate(skeletons: Skeletons, cameras: Mapping[str, ExoCamera], devices: Mapping[str, tuple],
              settings: WearerFacesSettings = WearerFacesSettings()) -> dict[str, FaceObservations]:
    """Each wearer's face observations in the exo images (module docstring, step 1).

    ``devices``: device -> (frames (T,) int, T_vio_rgb (T, 4, 4), S_world_vio, offsets (5, 3)):
    the calibrating frames, their RGB poses in the device's VIO world, its similarity into the
    world and the current face offsets (zeros: the glasses' centre). Returns device ->
    FaceObservations (devices without any: absent)."""
    names = list(devices)
    found: dict[str, list] = {d: [] for d in names}
    frame_row = {d: {int(f): i for i, f in enumerate(devices[d][0])} for d in names}
    anchors = {}  # device -> (T, 3) the face's mean point per frame, in the world
    for d in names:
        _, T_vio_rgb, S, offsets = devices[d]
        anchors[d] = face_points(T_vio_rgb, S, offsets).mean(axis=1)
    sigma_all = expected_error_px(skeletons.box, settings)
    for cam, camera in cameras.items():
        glasses = {d: _project(camera, anchors[d]) for d in names}  # (T, 2) per device, every frame at once
        rows_cam = np.flatnonzero(skeletons.view == cam)
        for frame in np.unique(skeletons.frame[rows_cam]):
            rows = rows_cam[skeletons.frame[rows_cam] == frame]
            present = [d for d in names if int(frame) in frame_row[d]]
            if not present:
                continue
            face = skeletons.face[rows]
            confident = face[:, :, 2] >= settings.min_confidence
            usable = confident.sum(axis=1) >= settings.min_face_keypoints
            if not usable.any():
                continue
            centre = np.array([face[i, confident[i], :2].mean(axis=0) if usable[i] else [np.nan, np.nan]
                               for i in range(len(rows))])
            projected = np.stack([glasses[d][frame_row[d][int(frame)]] for d in present])
            distance = np.linalg.norm(centre[:, None, :] - projected[None, :, :], axis=2)  # (skeletons, wearers)
            cost = np.where(np.isfinite(distance), distance, 1e9)
            for i, j in zip(*linear_sum_assignment(cost)):
                if not np.isfinite(distance[i, j]):
                    continue
                height = skeletons.box[rows[i], 3] - skeletons.box[rows[i], 1]
                others = np.delete(distance[i], j)
                others = others[np.isfinite(others)]
                if distance[i, j] > settings.gate_box_fraction * height:
                    continue
                if others.size and others.min() < settings.ambiguity_ratio * distance[i, j]:
                    continue
                d = present[j]
                for k in np.flatnonzero(confident[i]):
                    found[d].append((cam, frame_row[d][int(frame)], k, face[i, k, :2] + 0.5, sigma_all[rows[i], k]))
    out = {}
    for d, items in found.items():
        if items:
            cams, frame_rows, kps, uv, sigma = zip(*items)
            out[d] = FaceObservations(np.asarray(cams, dtype=str), np.asarray(frame_rows, dtype=np.int64),
                                      np.asarray(kps, dtype=np.int64), np.asarray(uv, dtype=np.float64).reshape(-1, 2),
                                      np.asarray(sigma, dtype=np.float64))
    return out


def fit_offsets(observations: FaceObservations, cameras: Mapping[str, ExoCamera], T_vio_rgb: np.ndarray,
                S_world_vio, initial: np.ndarray) -> np.ndarray:
    """(5, 3) one wearer's face offsets (RGB camera frame, m) with the rig held (step 2): a soft-L1
    fit of the whitened reprojection errors from ``initial`` (5, 3). Keypoints never seen keep
    their initial offset."""
    offsets = np.asarray(initial, dtype=np.float64).copy()
    seen = np.unique(observations.keypoints)

    def residuals(x):
        o = offsets.copy()
        o[seen] = x.reshape(-1, 3)
        X = face_points(T_vio_rgb, S_world_vio, o)[observations.frame_rows, observations.keypoints]
        r = reprojection_errors(observations, cameras, X) / observations.sigma_px[:, None]
        return np.where(np.isfinite(r), r, 1e3).ravel()

    fit = least_squares(residuals, offsets[seen].ravel(), loss="soft_l1", f_scale=3.0, method="trf", max_nfev=50)
    offsets[seen] = fit.x.reshape(-1, 3)
    return offsets


def product_rig(poses) -> tuple[dict[str, ExoCamera], dict[str, tuple]]:
    """A ``CameraPoses`` product as :func:`associate`'s arguments: exo camera -> ExoCamera, and
    device -> (frames (T,), T_world_rgb (T, 4, 4), identity, zero offsets (5, 3)): a product's RGB
    poses are in its world already, so each device's similarity is the identity."""
    cameras = {}
    for i in np.flatnonzero(poses.frame == STATIC_FRAME):
        lens = ColmapLens(str(poses.model[i]), int(poses.width[i]), int(poses.height[i]), poses.params[i])
        cameras[str(poses.view[i])] = ExoCamera(np.linalg.inv(poses.T_world_cam[i]), lens)
    devices = {}
    for d in poses.devices:
        rows = np.flatnonzero(poses.view == f"{d}/rgb")
        rows = rows[np.argsort(poses.frame[rows])]
        if len(rows):
            devices[d] = (poses.frame[rows], poses.T_world_cam[rows], Similarity.identity(), np.zeros((5, 3)))
    return cameras, devices


def face_agreement(poses, skeletons: Skeletons, settings: WearerFacesSettings = WearerFacesSettings()) -> dict:
    """Gt-free figures of a ``CameraPoses`` product: how well the wearers' faces in the exo
    images agree with it. Faces are associated under the product's poses and each wearer's
    offsets fitted with the rig held (every device's RGB rows give its glasses' trajectory).

    Returns ``face_error_median_sigmas``: the median over the associated keypoints of |2D error| /
    expected error: 1.18 at the noise level (the median of a unit 2D Gaussian's norm, sqrt(2 ln
    2)), larger when the exo cameras sit off the wearers' trajectories; ``face_observations``; and
    per exo camera ``face_error_median_sigmas_<cam>``. NaN figures with no association."""
    cameras, devices = product_rig(poses)
    found = associate(skeletons, cameras, devices, settings)
    errors, cams = [], []
    identity = Similarity.identity()
    for d, o in found.items():
        offsets = fit_offsets(o, cameras, devices[d][1], identity, np.zeros((5, 3)))
        X = face_points(devices[d][1], identity, offsets)[o.frame_rows, o.keypoints]
        errors.append(np.linalg.norm(reprojection_errors(o, cameras, X), axis=1) / o.sigma_px)
        cams.append(o.cameras)
    if not errors:
        return {"face_error_median_sigmas": float("nan"), "face_observations": 0}
    errors, cams = np.concatenate(errors), np.concatenate(cams)
    errors = np.where(np.isfinite(errors), errors, np.inf)
    return {"face_error_median_sigmas": float(np.median(errors)), "face_observations": int(len(errors)),
            **{f"{PER_CAMERA_PREFIX}{c}": float(np.median(errors[cams == c])) for c in sorted(set(cams))}}


PER_CAMERA_PREFIX = "face_error_median_sigmas_"


def per_camera(figures: dict) -> dict[str, float]:
    """camera -> its median face error of :func:`face_agreement`'s ``figures``."""
    return {k.removeprefix(PER_CAMERA_PREFIX): v for k, v in figures.items() if k.startswith(PER_CAMERA_PREFIX)}

