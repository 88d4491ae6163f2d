"""Exo cameras resected onto the wearers' faces: the way out of the SIFT rig's flat valley.

Why: an exo camera that sees its SIFT points at one depth band can slide sideways by d and turn
by d / D with almost no change in its images, so the rig BA leaves it wherever the SIFT data's
small biases put it: fencing_s02's exo cameras at 1.6 cm on one machine and 4.3 cm on others from
the same inputs and versions (docs/camera-poses.md, "Fifth pass"). The wearers' faces fit gt's exo
poses at the noise level in the solve's own world, its device trajectories held ("Fourth pass"),
but added to the rig BA they lose to ~48,000 SIFT observations. Here each decides what it knows:
the SIFT points fix a camera's orientation once its centre is given (``_following``: the
orientation that keeps their bearings), and the faces, seen at 1-9 m, fix the centre. With every
device's trajectory held (VIO through the rig's similarities, which the ego cameras' own SIFT
matches fix well), the exo centres and each wearer's face offsets are fitted jointly to the face
keypoints (the residuals of ``wearer_faces``, in expected errors, soft-L1), the faces
re-associated under the new poses each round.

A camera moves only where it has ``min_observations`` face keypoints, and only within
``max_shift_m`` and ``max_turn_deg`` of its SIFT pose: the valley is centimetres wide, a larger
move says the faces (a wrong association, a biased estimator) and not the SIFT data are off, and
the camera keeps its SIFT pose (``kept``).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import coo_matrix
from scipy.spatial.transform import Rotation

from eh_core.calibration.wearer_faces import (
    ExoCamera,
    Skeletons,
    WearerFacesSettings,
    associate,
    face_points,
    fit_offsets,
    product_rig,
    reprojection_errors,
)
from eh_core.camera_poses import STATIC_FRAME


@dataclasses.dataclass(frozen=True)
class FaceResectionSettings:
    """Settings of :func:`resect_exo_cameras` (this project's choices, measured on fencing_s02)."""

    rounds: int = 3
    """associate, then the joint fit; the second round re-associates under the moved cameras."""
    min_observations: int = 200
    """face keypoints a camera needs to be moved (fencing_s02's cameras have 550-820)."""
    max_shift_m: float = 0.25
    """a camera whose centre would move farther keeps its SIFT pose."""
    max_turn_deg: float = 1.5
    """... or whose orientation would turn farther."""
    loss_scale_sigmas: float = 3.0
    """soft-L1 scale of the whitened residuals (as ``fit_offsets``)."""


@dataclasses.dataclass(frozen=True)
class FaceResection:
    """The result: ``T_world_cam`` camera -> (4, 4) the new pose of each moved exo camera; per exo
    camera its ``shift_m``, ``turn_deg`` (the fit's move from the SIFT pose, taken or not) and face
    ``observations``; and ``kept``: the cameras left at their SIFT pose."""

    T_world_cam: dict
    shift_m: dict
    turn_deg: dict
    observations: dict
    kept: list

    def figures(self) -> dict:
        """Flat figures for a report: the largest shift / turn, the cameras kept, and per camera."""
        moved = [c for c in self.shift_m if c not in self.kept]
        return {"shift_m_max": max((self.shift_m[c] for c in moved), default=0.0),
                "turn_deg_max": max((self.turn_deg[c] for c in moved), default=0.0),
                "cameras_kept": list(self.kept),
                **{f"shift_m_{c}": v for c, v in self.shift_m.items()},
                **{f"turn_deg_{c}": v for c, v in self.turn_deg.items()},
                **{f"observations_{c}": v for c, v in self.observations.items()}}


def _following(camera: ExoCamera, anchors: np.ndarray, shift: np.ndarray) -> np.ndarray:
    """(4, 4) T_cam_world of ``camera`` moved by ``shift`` (3,) world metres and turned so that its
    ``anchors`` (M, 3) world points keep their bearings as well as a rotation can (Kabsch on the
    unit bearings): the move along the SIFT valley, where the camera's own points pin the
    orientation once the centre is given."""
    T = camera.T_cam_world
    centre = -T[:3, :3].T @ T[:3, 3]
    b0 = (anchors - centre) @ T[:3, :3].T  # bearings in the camera frame, before
    b0 /= np.linalg.norm(b0, axis=1, keepdims=True)
    w = anchors - (centre + shift)  # world directions from the new centre
    w /= np.linalg.norm(w, axis=1, keepdims=True)
    U, _, Vt = np.linalg.svd(b0.T @ w)  # R = argmin sum |R w_i - b0_i|^2
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    R = U @ D @ Vt
    out = np.eye(4)
    out[:3, :3], out[:3, 3] = R, -R @ (centre + shift)
    return out


def _sparsity(obs: list, cam_cols: dict, dev_col: dict, n_params: int) -> coo_matrix:
    """(2K, n_params) 0/1: observation k's two residuals depend on its camera's parameters
    (``cam_cols``: camera -> their columns, where the camera moves) and its wearer's 3 offsets of
    its keypoint."""
    rows, cols = [], []
    first = 0
    for d, o, cams in obs:
        r = first + np.arange(len(o))
        for c, columns in cam_cols.items():
            k = r[cams == c]
            rows.append(np.repeat(k, len(columns))), cols.append(np.tile(columns, len(k)))
        rows.append(np.repeat(r, 3)), cols.append((dev_col[d] + 3 * o.keypoints[:, None] + np.arange(3)).ravel())
        first += len(o)
    rows, cols = np.concatenate(rows), np.concatenate(cols)
    rows = np.r_[2 * rows, 2 * rows + 1]  # both image axes
    cols = np.r_[cols, cols]
    return coo_matrix((np.ones(len(rows), dtype=int), (rows, cols)), shape=(2 * first, n_params))


def _joint_fit(found: dict, cameras: dict, devices: dict, offsets: dict, movable: list, anchors: dict,
               settings: FaceResectionSettings) -> tuple[dict, dict]:
    """One least-squares fit of the ``movable`` cameras and every associated wearer's offsets to
    their face keypoints; returns (cameras, offsets). A camera moves along its valley: 3
    parameters, its centre, the orientation following (``_following`` of its ``anchors``); then 15
    offsets per wearer. Each residual depends on one camera and one wearer (the Jacobian's sparsity)."""
    names = list(found)
    cam_cols = {c: np.arange(3 * i, 3 * i + 3) for i, c in enumerate(movable)}
    n = 3 * len(movable)
    dev_col = {d: n + 15 * i for i, d in enumerate(names)}
    obs = [(d, o, o.cameras) for d, o in found.items()]
    sparsity = _sparsity(obs, cam_cols, dev_col, n + 15 * len(names))

    def unpack(x):
        cams = dict(cameras)
        for c, columns in cam_cols.items():
            cams[c] = ExoCamera(_following(cameras[c], anchors[c], x[columns]), cameras[c].lens)
        return cams, {d: offsets[d] + x[dev_col[d]:dev_col[d] + 15].reshape(5, 3) for d in names}

    def residuals(x):
        cams, offs = unpack(x)
        out = []
        for d, o, _ in obs:
            X = face_points(devices[d][1], devices[d][2], offs[d])[o.frame_rows, o.keypoints]
            r = reprojection_errors(o, cams, X) / o.sigma_px[:, None]  # whitened, as fit_offsets'
            out.append(np.where(np.isfinite(r), r, 1e3).ravel())
        return np.concatenate(out)

    fit = least_squares(residuals, np.zeros(sparsity.shape[1]), jac_sparsity=sparsity, loss="soft_l1",
                        f_scale=settings.loss_scale_sigmas, x_scale=1e-2, method="trf", max_nfev=100)  # metres
    return unpack(fit.x)


def resect_exo_cameras(poses, skeletons: Skeletons, anchors: dict,
                       settings: FaceResectionSettings = FaceResectionSettings(),
                       faces: WearerFacesSettings = WearerFacesSettings()) -> FaceResection:
    """The exo cameras of a ``CameraPoses`` product fitted to the wearers' faces (module docstring).

    ``skeletons``: the estimator's exo skeletons (``Skeletons.from_keypoints2d``). ``anchors``:
    camera -> (M, 3) world points it sees (its SIFT points): each camera moves along its SIFT
    valley, its orientation following its centre; a camera without anchors keeps its pose. Every
    device's RGB poses are held. Why not all 6 degrees of freedom: the heads lie in a slab at about
    the cameras' height, a weak hold on the orientations (a 6-DoF prototype on fencing_s02 turned
    the cameras away from gt while their centres improved). Returns a :class:`FaceResection`;
    apply it with :func:`with_resection`."""
    start, devices = product_rig(poses)
    cameras = dict(start)
    offsets = {d: np.zeros((5, 3)) for d in devices}
    counts: dict = {c: 0 for c in cameras}
    for _ in range(settings.rounds):
        found = associate(skeletons, cameras, {d: (*v[:3], offsets[d]) for d, v in devices.items()}, faces)
        if not found:
            break
        for d, o in found.items():  # from the glasses' centre in the first round, then the last fit
            offsets[d] = fit_offsets(o, cameras, devices[d][1], devices[d][2], offsets[d])
        counts = {c: int(sum((o.cameras == c).sum() for o in found.values())) for c in cameras}
        movable = [c for c in cameras if counts[c] >= settings.min_observations and c in anchors]
        if not movable:
            break
        cameras, fitted = _joint_fit(found, cameras, devices, offsets, movable, anchors, settings)
        offsets.update(fitted)
    shift, turn, kept, T_world_cam = {}, {}, [], {}
    for c, cam in cameras.items():
        T0, T1 = start[c].T_cam_world, cam.T_cam_world
        shift[c] = float(np.linalg.norm(T0[:3, :3].T @ T0[:3, 3] - T1[:3, :3].T @ T1[:3, 3]))
        turn[c] = float(np.degrees(Rotation.from_matrix(T1[:3, :3] @ T0[:3, :3].T).magnitude()))
        moved = shift[c] > 0 or turn[c] > 0
        if not moved or shift[c] > settings.max_shift_m or turn[c] > settings.max_turn_deg:
            kept.append(c)
        else:
            T_world_cam[c] = np.linalg.inv(T1)
    return FaceResection(T_world_cam, shift, turn, counts, kept)


def with_resection(poses, resection: FaceResection):
    """``poses`` (a ``CameraPoses``) with its exo rows replaced by the resection's poses."""
    T = poses.T_world_cam.copy()
    for i in np.flatnonzero(poses.frame == STATIC_FRAME):
        T[i] = resection.T_world_cam.get(str(poses.view[i]), T[i])
    return dataclasses.replace(poses, T_world_cam=T)
