"""One robust bundle adjustment of the whole rig: static exo cameras, 3D points, and each
device's VIO world.

Static exo cameras have one pose each (all their frames' observations pooled); each device's
VIO world enters through a 7-DoF similarity (the first device's is held at identity: it defines
the world, metric from VIO). Ego frames have no pose of their own:
``T_cam_world(f) = T_cam_vio(f) @ S_world_vio^-1``, so VIO's relative poses constrain the points
and, through them, the exo cameras. Intrinsics are fixed.

Laid out as aniposelib's ``bundle_adjust``: a :class:`RigLayout` says where each block sits in
the parameter vector (exo poses as rotation vector + translation, then the free devices'
similarities, then the points) and in the residual vector (exo cameras, then devices, two rows
per observation); :func:`pack`, :func:`unpack`, :func:`residuals` and :func:`jac_sparsity`
work on it at module level, and :func:`bundle_adjust_rig` runs the fit.

Written with scipy ``least_squares`` (sparse Jacobian by finite differences, or :func:`jacobian`)
rather than pycolmap's bundle adjuster: pycolmap has no parameter block for "a VIO trajectory
under an unknown similarity" nor for one pose shared by several images.

Pixels: observations are COLMAP's (centre at +0.5); the project's lenses take -0.5.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence

import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import coo_matrix, csr_matrix
from scipy.spatial.transform import Rotation

from eh_core.calibration.alignment import (
    Similarity,
    similarity_from_params,
    similarity_from_yaw_translation,
    similarity_to_params,
    yaw_translation_to_params,
)
from eh_core.calibration.localization import EgoRegistrationError
from eh_core.calibration.wearer_faces import FACE_KEYPOINTS, SIFT_SIGMA_PX, FaceObservations
from eh_core.cameras.base import CameraModel
from eh_core.cameras.colmap_lens import ColmapLens
from eh_core.progress import track


@dataclasses.dataclass(frozen=True)
class Observations:
    """2D observations of model points by one camera (all frames of a static exo camera pooled,
    or all frames of one device).

    lens        the exo camera's lens; for a device: one lens per frame (a list)
    point_rows  (K,) rows of the points array
    uv          (K, 2) COLMAP pixels
    frame_rows  (K,) for a device: row of each observation's frame in ``T_vio_cam``; else None
    """

    lens: ColmapLens | Sequence[ColmapLens]
    point_rows: np.ndarray
    uv: np.ndarray
    frame_rows: np.ndarray | None = None


@dataclasses.dataclass(frozen=True)
class RigSolution:
    """Result of :func:`bundle_adjust_rig` (world = the first device's VIO frame, metres).

    points        (N, 3)
    T_cam_world   exo camera -> (4, 4) one pose per static camera
    S_world_vio   device -> Similarity (identity for the first device)
    rms_px        "exo" / "ego" / "faces" -> RMS reprojection error of the inlier observations (px;
                  faces: in units of each keypoint's expected error)
    num_observations  "exo" / "ego" / "faces" -> observations in the final fit
    face_offsets  device -> (5, 3) its wearer's face keypoints in the RGB camera frame (m); only
                  devices with face observations
    """

    points: np.ndarray
    T_cam_world: dict
    S_world_vio: dict
    rms_px: dict
    num_observations: dict
    face_offsets: dict = dataclasses.field(default_factory=dict)


@dataclasses.dataclass(frozen=True)
class RigLayout:
    """Where the blocks sit in the parameter and residual vectors.

    cameras      exo cameras, in parameter order (6 parameters each)
    devices      devices; ``devices[0]`` is held (not in the parameters), the others have ``dof``
    num_points   3D points (3 parameters each)
    dof          7 (similarity) or 4 (gravity-metric: yaw + translation)
    obs_starts   (len(cameras) + len(devices) + len(face_devices) + 1,) first observation of each
                 camera / device / wearer's faces
    face_devices devices with face observations: their face offsets (5 x 3 each) come last
    """

    cameras: tuple
    devices: tuple
    num_points: int
    dof: int
    obs_starts: np.ndarray
    face_devices: tuple = ()

    @property
    def off_dev(self) -> int:
        return 6 * len(self.cameras)

    @property
    def off_pts(self) -> int:
        return self.off_dev + self.dof * (len(self.devices) - 1)

    @property
    def off_faces(self) -> int:
        return self.off_pts + 3 * self.num_points

    @property
    def num_params(self) -> int:
        return self.off_faces + 3 * len(FACE_KEYPOINTS) * len(self.face_devices)

    @property
    def first_face_observation(self) -> int:
        return int(self.obs_starts[len(self.cameras) + len(self.devices)])

    @property
    def num_observations(self) -> int:
        return int(self.obs_starts[-1])


@dataclasses.dataclass(frozen=True)
class RigData:
    """The observations of a rig BA with what the residuals need of them, computed once.

    exo         camera -> Observations;  exo_lens: camera -> its lens model
    devices     device -> (T_vio_cam (T, 4, 4), Observations with one lens per frame)
    T_cam_vio   device -> (T, 4, 4)
    lens_blocks device -> [(lens model, (K_b,) observation indices)]: observations by lens
    faces       device -> FaceObservations (``eh_core.calibration.wearer_faces``; frames as the
                device's ``T_vio_cam``, which is its RGB camera's)
    face_blocks device -> [(camera index in the exo order, (K_b,) observation indices)]
    face_weight device -> (K,) ``SIFT_SIGMA_PX / sigma_px``: a face residual in SIFT-keypoint pixels
    """

    exo: Mapping[str, Observations]
    exo_lens: dict
    devices: Mapping[str, tuple]
    T_cam_vio: dict
    lens_blocks: dict
    faces: Mapping[str, FaceObservations] = dataclasses.field(default_factory=dict)
    face_blocks: dict = dataclasses.field(default_factory=dict)
    face_weight: dict = dataclasses.field(default_factory=dict)


def rig_data(exo: Mapping[str, Observations], devices: Mapping[str, tuple],
             faces: Mapping[str, FaceObservations] | None = None) -> RigData:
    """:class:`RigData` of exo camera, device and (optionally) wearer-face observations (see
    :func:`bundle_adjust_rig`); face observations of a camera without exo observations or of an
    unknown device are not used."""
    lens_blocks: dict[str, list[tuple[CameraModel, np.ndarray]]] = {}
    for d in devices:
        _, obs = devices[d]
        keys: dict[tuple, list[int]] = {}
        lens_of: dict[tuple, ColmapLens] = {}
        for k, f in enumerate(obs.frame_rows):
            lens = obs.lens[f]
            keys.setdefault(lens.key, []).append(k)
            lens_of.setdefault(lens.key, lens)
        lens_blocks[d] = [(lens_of[key].camera(), np.array(idx)) for key, idx in keys.items()]
    cams = list(exo)
    used, face_blocks, face_weight = {}, {}, {}
    for d, o in (faces or {}).items():
        keep = np.isin(o.cameras, cams)
        if d not in devices or not keep.any():
            continue
        o = FaceObservations(o.cameras[keep], o.frame_rows[keep], o.keypoints[keep], o.uv[keep], o.sigma_px[keep])
        used[d] = o
        face_blocks[d] = [(cams.index(c), np.flatnonzero(o.cameras == c)) for c in cams if (o.cameras == c).any()]
        face_weight[d] = SIFT_SIGMA_PX / o.sigma_px
    return RigData(exo, {c: exo[c].lens.camera() for c in exo}, devices,
                   {d: np.linalg.inv(devices[d][0]) for d in devices}, lens_blocks, used, face_blocks, face_weight)


def rig_layout(data: RigData, num_points: int, gravity_metric: bool = False) -> RigLayout:
    cams, devs = tuple(data.exo), tuple(data.devices)
    face_devs = tuple(d for d in devs if d in data.faces)
    sizes = ([len(data.exo[c].uv) for c in cams] + [len(data.devices[d][1].uv) for d in devs]
             + [len(data.faces[d]) for d in face_devs])
    return RigLayout(cams, devs, num_points, 4 if gravity_metric else 7, np.r_[0, np.cumsum(sizes)], face_devs)


def _device_codec(layout: RigLayout):
    if layout.dof == 4:
        return yaw_translation_to_params, similarity_from_yaw_translation
    return similarity_to_params, similarity_from_params


def pack(layout: RigLayout, points: np.ndarray, exo_init: Mapping[str, np.ndarray],
         S_init: Mapping[str, Similarity], face_offsets: Mapping[str, np.ndarray] | None = None) -> np.ndarray:
    """(num_params,) parameters of exo poses ``T_cam_world``, free devices' ``S_world_vio``, points
    and the face offsets (device -> (5, 3); zeros where not given)."""
    to_params, _ = _device_codec(layout)
    off_cam, off_dev, dof = 0, layout.off_dev, layout.dof
    x = np.zeros(layout.num_params)
    for i, c in enumerate(layout.cameras):
        x[off_cam + 6 * i:off_cam + 6 * i + 3] = Rotation.from_matrix(exo_init[c][:3, :3]).as_rotvec()
        x[off_cam + 6 * i + 3:off_cam + 6 * i + 6] = exo_init[c][:3, 3]
    for i, d in enumerate(layout.devices[1:]):
        x[off_dev + dof * i:off_dev + dof * i + dof] = to_params(S_init[d])
    x[layout.off_pts:layout.off_faces] = np.asarray(points, dtype=np.float64).ravel()
    for i, d in enumerate(layout.face_devices):
        if face_offsets is not None and d in face_offsets:
            x[_face_slice(layout, i)] = np.asarray(face_offsets[d], dtype=np.float64).ravel()
    return x


def _face_slice(layout: RigLayout, i: int) -> slice:
    """Parameters of the ``i``-th face device's offsets."""
    n = 3 * len(FACE_KEYPOINTS)
    return slice(layout.off_faces + n * i, layout.off_faces + n * (i + 1))


def unpack_faces(layout: RigLayout, x: np.ndarray) -> dict:
    """device -> (5, 3) face offsets of ``x`` (face devices only)."""
    return {d: x[_face_slice(layout, i)].reshape(-1, 3).copy() for i, d in enumerate(layout.face_devices)}


def unpack(layout: RigLayout, x: np.ndarray, S_held: Similarity) -> tuple[np.ndarray, dict, dict]:
    """(points (N, 3), camera -> T_cam_world, device -> S_world_vio) of ``x``; the first device
    gets ``S_held``."""
    _, from_params = _device_codec(layout)
    off_cam, off_dev, dof = 0, layout.off_dev, layout.dof
    X = x[layout.off_pts:layout.off_faces].reshape(-1, 3)
    poses = {}
    for i, c in enumerate(layout.cameras):
        T = np.eye(4)
        T[:3, :3] = Rotation.from_rotvec(x[off_cam + 6 * i:off_cam + 6 * i + 3]).as_matrix()
        T[:3, 3] = x[off_cam + 6 * i + 3:off_cam + 6 * i + 6]
        poses[c] = T
    sims = {layout.devices[0]: S_held}
    for i, d in enumerate(layout.devices[1:]):
        sims[d] = from_params(x[off_dev + dof * i:off_dev + dof * i + dof])
    return X, poses, sims


def residuals(x: np.ndarray, layout: RigLayout, data: RigData, S_held: Similarity) -> np.ndarray:
    """(num_observations, 2) reprojection errors (px) in the layout's order; an observation whose
    point left the lens (NaN projection) gets a large, finite 1e3."""
    X, poses, sims = unpack(layout, x, S_held)
    starts, cams = layout.obs_starts, layout.cameras
    out = np.empty((starts[-1], 2))
    for i, c in enumerate(cams):
        o = data.exo[c]
        Xc = X[o.point_rows] @ poses[c][:3, :3].T + poses[c][:3, 3]
        out[starts[i]:starts[i + 1]] = data.exo_lens[c].project(Xc) - (o.uv - 0.5)
    for j, d in enumerate(layout.devices):
        o = data.devices[d][1]
        X_vio = sims[d].inverse().apply(X[o.point_rows])
        T = data.T_cam_vio[d][o.frame_rows]
        Xc = np.einsum("nij,nj->ni", T[:, :3, :3], X_vio) + T[:, :3, 3]
        r = np.empty((len(o.uv), 2))
        for lens, idx in data.lens_blocks[d]:
            r[idx] = lens.project(Xc[idx]) - (o.uv[idx] - 0.5)
        out[starts[len(cams) + j]:starts[len(cams) + j + 1]] = r
    offsets, first = unpack_faces(layout, x), len(cams) + len(layout.devices)
    for j, d in enumerate(layout.face_devices):
        out[starts[first + j]:starts[first + j + 1]] = _face_residuals(d, offsets[d], poses, sims[d], data)
    return np.where(np.isfinite(out), out, 1e3)  # left the lens: large, finite


def _face_world_points(d: str, offsets: np.ndarray, S: Similarity, data: RigData) -> tuple[np.ndarray, np.ndarray]:
    """((K, 3) the world points of device ``d``'s face observations, (K, 3) the same in its VIO world)."""
    o = data.faces[d]
    T = data.devices[d][0][o.frame_rows]  # T_vio_cam of the RGB camera, per observation
    X_vio = np.einsum("nij,nj->ni", T[:, :3, :3], offsets[o.keypoints]) + T[:, :3, 3]
    return S.apply(X_vio), X_vio


def _face_residuals(d: str, offsets: np.ndarray, poses: dict, S: Similarity, data: RigData) -> np.ndarray:
    """(K, 2) device ``d``'s face observations' reprojection errors in SIFT-keypoint pixels."""
    o = data.faces[d]
    X, _ = _face_world_points(d, offsets, S, data)
    r = np.empty((len(o), 2))
    cams = tuple(data.exo)
    for i, idx in data.face_blocks[d]:
        T = poses[cams[i]]
        r[idx] = data.exo_lens[cams[i]].project(X[idx] @ T[:3, :3].T + T[:3, 3]) - (o.uv[idx] - 0.5)
    return r * data.face_weight[d][:, None]


def _column_blocks(layout: RigLayout, data: RigData) -> list[tuple[int, np.ndarray]]:
    """Per exo camera, then per device: (first observation, (K, k) the parameter columns each of
    its K observations depends on), in the order the Jacobian's blocks hold them: the camera's 6
    pose parameters or the device's ``dof`` similarity parameters (none for the held device),
    then the point's 3."""
    def point_cols(point_rows: np.ndarray) -> np.ndarray:
        return layout.off_pts + 3 * point_rows[:, None] + np.arange(3)

    starts, blocks = layout.obs_starts, []
    for i, c in enumerate(layout.cameras):
        o = data.exo[c]
        blocks.append((starts[i], np.c_[np.tile(6 * i + np.arange(6), (len(o.uv), 1)), point_cols(o.point_rows)]))
    for j, d in enumerate(layout.devices):
        o = data.devices[d][1]
        cols = point_cols(o.point_rows)
        if j > 0:
            cols = np.c_[np.tile(layout.off_dev + layout.dof * (j - 1) + np.arange(layout.dof), (len(o.uv), 1)), cols]
        blocks.append((starts[len(layout.cameras) + j], cols))
    first = len(layout.cameras) + len(layout.devices)
    for j, d in enumerate(layout.face_devices):
        o = data.faces[d]
        cam_index = np.empty(len(o), dtype=np.int64)
        for i, idx in data.face_blocks[d]:
            cam_index[idx] = i
        cols = [6 * cam_index[:, None] + np.arange(6)]
        jd = layout.devices.index(d)
        if jd > 0:
            cols.append(np.tile(layout.off_dev + layout.dof * (jd - 1) + np.arange(layout.dof), (len(o), 1)))
        cols.append(_face_slice(layout, j).start + 3 * o.keypoints[:, None] + np.arange(3))
        blocks.append((starts[first + j], np.concatenate(cols, axis=1)))
    return blocks


def _assemble(layout: RigLayout, blocks: list[tuple[int, np.ndarray]], values: list[np.ndarray]) -> csr_matrix:
    """(2 num_observations, num_params) from :func:`_column_blocks` and per block (K, 2, k)
    values (row x of an observation, then row y)."""
    rows, cols = [], []
    for first_obs, columns in blocks:
        n, k = columns.shape
        r = 2 * (first_obs + np.arange(n))
        rows.append(np.repeat(np.c_[r, r + 1], k, axis=1).ravel())
        cols.append(np.repeat(columns[:, None, :], 2, axis=1).ravel())
    return coo_matrix((np.concatenate([v.ravel() for v in values]), (np.concatenate(rows), np.concatenate(cols))),
                      shape=(2 * layout.num_observations, layout.num_params)).tocsr()


def jac_sparsity(layout: RigLayout, data: RigData) -> csr_matrix:
    """(2 num_observations, num_params) which parameters each residual row depends on: its
    camera's pose or its device's similarity (none for the held device) and its point."""
    blocks = _column_blocks(layout, data)
    return _assemble(layout, blocks, [np.ones((len(c), 2, c.shape[1]), np.int8) for _, c in blocks])


def _skew(v: np.ndarray) -> np.ndarray:
    """(N, 3) -> (N, 3, 3) cross-product matrices ``[v]x``."""
    out = np.zeros((len(v), 3, 3))
    out[:, 0, 1], out[:, 0, 2], out[:, 1, 2] = -v[:, 2], v[:, 1], -v[:, 0]
    out[:, 1, 0], out[:, 2, 0], out[:, 2, 1] = v[:, 2], -v[:, 1], v[:, 0]
    return out


def _right_jacobian(rotvec: np.ndarray) -> np.ndarray:
    """(3, 3) right Jacobian of SO(3) at ``rotvec``: ``R(r + d) = R(r) exp([J_r(r) d]x)`` to first
    order, so a rotation-vector parameter's derivative is the tangent-space one times ``J_r``."""
    theta = float(np.linalg.norm(rotvec))
    K = _skew(rotvec[None])[0]
    if theta < 1e-8:
        return np.eye(3) - 0.5 * K
    return (np.eye(3) - (1 - np.cos(theta)) / theta**2 * K + (theta - np.sin(theta)) / theta**3 * K @ K)


def _projection_jacobian(lens: CameraModel, Xc: np.ndarray) -> np.ndarray:
    """(K, 2, 3) d pixel / d camera-frame point, by central differences of the lens model (the
    lens classes have no analytic derivative; 6 vectorized projections, against one full residual
    evaluation per column group for scipy's finite differences of the whole problem)."""
    J = np.empty((len(Xc), 2, 3))
    step = 1e-6 * np.maximum(np.linalg.norm(Xc, axis=1), 1e-3)
    for k in range(3):
        d = np.zeros_like(Xc)
        d[:, k] = step
        J[:, :, k] = (lens.project(Xc + d) - lens.project(Xc - d)) / (2 * step[:, None])
    return J


def jacobian(x: np.ndarray, layout: RigLayout, data: RigData, S_held: Similarity) -> csr_matrix:
    """(2 num_observations, num_params) Jacobian of :func:`residuals`, with the sparsity of
    :func:`jac_sparsity`: the lens part by central differences (:func:`_projection_jacobian`),
    the rigid and similarity transforms by the chain rule. Rows of an observation whose point
    left the lens (residual held at 1e3, a NaN projection) are zero.

    Exo ``Xc = R(r) X + t``: d/dX = R, d/dt = I, d/dr = -R [X]x J_r(r).
    Device ``X_vio = S^-1(X) = R^T (X - t) / s``, ``Xc = T_cam_vio X_vio``: d X_vio/dX = R^T / s,
    d/dt = -R^T / s, d/d(log s) = -X_vio, d/dr = [X_vio]x J_r(r); gravity-metric (yaw psi about z,
    s = 1): d/dpsi = -e_z x X_vio."""
    X, poses, sims = unpack(layout, x, S_held)
    cams, dof = layout.cameras, layout.dof
    values = []  # per block of _column_blocks, (K, 2, k) in its column order
    for i, c in enumerate(cams):
        d_pose, d_point = _exo_jacobian(data.exo_lens[c], poses[c], X[data.exo[c].point_rows], x[6 * i:6 * i + 3])
        values.append(np.concatenate([d_pose, d_point], axis=2))  # rotvec, t, point
    for j, d in enumerate(layout.devices):
        o = data.devices[d][1]
        S = sims[d]
        X_vio = S.inverse().apply(X[o.point_rows])
        T = data.T_cam_vio[d][o.frame_rows]
        Xc = np.einsum("nij,nj->ni", T[:, :3, :3], X_vio) + T[:, :3, 3]
        P = np.empty((len(Xc), 2, 3))
        for lens, idx in data.lens_blocks[d]:
            P[idx] = _projection_jacobian(lens, Xc[idx])
        PR = P @ T[:, :3, :3]  # d pixel / d X_vio
        J_point = PR @ (S.R.T / S.scale)
        if j == 0:  # the held device: its similarity is no parameter
            values.append(J_point)
            continue
        first = layout.off_dev + dof * (j - 1)
        d_t = np.broadcast_to(-S.R.T / S.scale, (len(Xc), 3, 3))
        if dof == 7:  # log scale, rotation vector, translation
            d_dev = np.concatenate([-X_vio[:, :, None], _skew(X_vio) @ _right_jacobian(x[first + 1:first + 4]), d_t],
                                   axis=2)
        else:  # yaw, translation
            d_dev = np.concatenate([-np.cross([0.0, 0.0, 1.0], X_vio)[:, :, None], d_t], axis=2)
        values.append(np.concatenate([PR @ d_dev, J_point], axis=2))
    offsets = unpack_faces(layout, x)
    for d in layout.face_devices:
        values.append(_face_jacobian(d, offsets[d], x, layout, data, poses, sims[d]))
    for J in values:  # a point that left the lens: residual held constant, so zero rows
        J[~np.isfinite(J).all(axis=(1, 2))] = 0.0
    return _assemble(layout, _column_blocks(layout, data), values)


def _exo_jacobian(lens: CameraModel, T_cam_world: np.ndarray, Xw: np.ndarray,
                  rotvec: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """((K, 2, 6), (K, 2, 3)): d pixel / d the exo camera's pose (rotation vector ``rotvec``, then
    translation) and / d the world points ``Xw`` (K, 3) it sees. ``Xc = R(r) X + t``: d/dX = R,
    d/dt = I, d/dr = -R [X]x J_r(r)."""
    R = T_cam_world[:3, :3]
    P = _projection_jacobian(lens, Xw @ R.T + T_cam_world[:3, 3])
    d_r = -np.einsum("ij,njk->nik", R, _skew(Xw)) @ _right_jacobian(rotvec)
    return np.concatenate([P @ d_r, P], axis=2), P @ R


def _face_jacobian(d: str, offsets: np.ndarray, x: np.ndarray, layout: RigLayout, data: RigData, poses: dict,
                   S: Similarity) -> np.ndarray:
    """(K, 2, k) device ``d``'s face residuals' Jacobian in :func:`_column_blocks`' column order:
    the exo camera's pose (as :func:`jacobian`'s exo block), the device's similarity (none when
    held) and the keypoint's offset. ``X = s R X_vio + t``, ``X_vio = R_t o + t_t``: d/d(log s) =
    X - t, d/dr = -s R [X_vio]x J_r(r), d/dt = I, d/do = s R R_t; gravity-metric d/dpsi = e_z x (X - t)."""
    o = data.faces[d]
    X, X_vio = _face_world_points(d, offsets, S, data)
    cams = tuple(data.exo)
    P_world = np.empty((len(o), 2, 3))  # d pixel / d world point
    d_cam = np.empty((len(o), 2, 6))
    for i, idx in data.face_blocks[d]:
        d_cam[idx], P_world[idx] = _exo_jacobian(data.exo_lens[cams[i]], poses[cams[i]], X[idx], x[6 * i:6 * i + 3])
    T = data.devices[d][0][o.frame_rows]
    d_offset = P_world @ (S.scale * S.R) @ T[:, :3, :3]
    parts = [d_cam]
    jd = layout.devices.index(d)
    if jd > 0:
        first = layout.off_dev + layout.dof * (jd - 1)
        if layout.dof == 7:
            d_S = np.concatenate([(X - S.t)[:, :, None],
                                  -S.scale * S.R @ _skew(X_vio) @ _right_jacobian(x[first + 1:first + 4]),
                                  np.broadcast_to(np.eye(3), (len(o), 3, 3))], axis=2)
        else:
            d_S = np.concatenate([np.cross([0.0, 0.0, 1.0], X - S.t)[:, :, None],
                                  np.broadcast_to(np.eye(3), (len(o), 3, 3))], axis=2)
        parts.append(P_world @ d_S)
    parts.append(d_offset)
    return np.concatenate(parts, axis=2) * data.face_weight[d][:, None, None]


def bundle_adjust_rig(points: np.ndarray, exo_init: Mapping[str, np.ndarray], exo: Mapping[str, Observations],
                      devices: Mapping[str, tuple], S_init: Mapping[str, Similarity], *, loss_scale_px: float = 1.5,
                      gate_px: float = 4.0, max_nfev: int = 30, gravity_metric: bool = False,
                      analytic_jacobian: bool = False, faces: Mapping[str, FaceObservations] | None = None,
                      face_offsets: Mapping[str, np.ndarray] | None = None,
                      face_gate_sigmas: float = 4.0) -> RigSolution:
    """One robust bundle adjustment of everything (module docstring).

    ``points`` (N, 3) and ``exo_init`` (camera -> T_cam_world) in the first device's VIO frame;
    ``devices``: device -> (T_vio_cam (T, 4, 4), Observations with one lens per frame);
    ``S_init``: device -> initial S_world_vio. Observations further than ``gate_px`` from their
    projection after a first fit are dropped and the fit repeated. ``gravity_metric``: every VIO
    world is gravity-aligned (z up) and metric, as Aria's are, so a device's S_world_vio is a
    rotation about z plus a translation (4 DoF, scale 1) instead of a free similarity: then every
    device, not only the first, pins the tilt and scale of the model. ``analytic_jacobian``:
    :func:`jacobian` instead of scipy's finite differences over the sparsity (the same fit to
    ~1e-8 relative in the Jacobian, fewer lens evaluations; docs/performance.md). ``faces``:
    device -> FaceObservations of its wearer in the exo images (``eh_core.calibration.wearer_faces``),
    points rigid to its RGB camera with offsets ``face_offsets`` (device -> (5, 3), the start;
    zeros where not given) fitted too; a face observation is dropped beyond ``face_gate_sigmas``
    expected errors.
    """
    if not list(devices):
        raise EgoRegistrationError("bundle_adjust_rig: no device (the world comes from VIO)")
    data = rig_data(exo, devices, faces)
    layout = rig_layout(data, len(points), gravity_metric)
    S_held = S_init[layout.devices[0]]
    sparsity_full = jac_sparsity(layout, data)
    starts = layout.obs_starts
    # The gate per observation: px for SIFT keypoints; a face residual is in SIFT-keypoint pixels
    # (its error x SIFT_SIGMA_PX / its expected error), so its gate is face_gate_sigmas of those.
    gate = np.full(starts[-1], gate_px)
    gate[layout.first_face_observation:] = face_gate_sigmas * SIFT_SIGMA_PX

    x = pack(layout, points, exo_init, S_init, face_offsets)
    keep = np.ones(starts[-1], bool)
    for _ in track(range(2), "bundle adjustment (rounds)"):  # fit, drop observations beyond the gate, refit
        rows2 = np.repeat(np.flatnonzero(keep) * 2, 2) + np.tile([0, 1], int(keep.sum()))
        sparsity = sparsity_full[rows2]

        def kept_residuals(params, mask=keep):
            return residuals(params, layout, data, S_held)[mask].ravel()

        if analytic_jacobian:
            jac_options = {"jac": lambda params, rows=rows2: jacobian(params, layout, data, S_held)[rows]}
        else:
            jac_options = {"jac_sparsity": sparsity}
        fit = least_squares(kept_residuals, x, **jac_options, loss="soft_l1", f_scale=loss_scale_px,
                            x_scale="jac", method="trf", tr_solver="lsmr", max_nfev=max_nfev)
        x = fit.x
        keep = np.linalg.norm(residuals(x, layout, data, S_held), axis=1) < gate
    X, poses, sims = unpack(layout, x, S_held)
    r = np.linalg.norm(residuals(x, layout, data, S_held), axis=1)
    index, n_exo, n_faces = np.arange(starts[-1]), starts[len(layout.cameras)], layout.first_face_observation
    groups = {"exo": index < n_exo, "ego": (index >= n_exo) & (index < n_faces), "faces": index >= n_faces}
    r[n_faces:] /= SIFT_SIGMA_PX  # faces: in expected errors
    rms = {g: float(np.sqrt(np.mean(r[m & keep] ** 2))) if (m & keep).any() else float("nan") for g, m in groups.items()}
    counts = {g: int((m & keep).sum()) for g, m in groups.items()}
    return RigSolution(X, poses, {d: Similarity(s.scale, s.R, s.t) for d, s in sims.items()}, rms, counts,
                       unpack_faces(layout, x))
