"""Motion models of a track: KF-2D over a box, KF-3D over a world point (filterpy ``KalmanFilter``).

* :class:`BoxKalmanFilter` — SORT's constant-velocity box model (Bewley et al., ICIP 2016,
  abewley/sort ``KalmanBoxTracker``): state ``[u, v, s, r, du, dv, ds]`` (box centre, area,
  aspect ratio w/h held constant), measurement ``[u, v, s, r]``; noise matrices as in SORT.
* :class:`StaticBox` — no motion model: the prediction is the last observed box. Only for
  ablations (how much the Kalman prediction buys).
* :class:`PointKalmanFilter` — KF-3D over ``[x, y, z, dx, dy, dz]`` (world frame, metres,
  constant velocity, discrete white-noise acceleration), for a person's 3D root.
"""

from __future__ import annotations

import numpy as np
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import KalmanFilter


def ltwh_to_usr(box_ltwh: np.ndarray) -> np.ndarray:
    """(4,) ``left, top, width, height`` -> (4,) ``u, v, s, r`` (centre, area, width / height)."""
    l, t, w, h = np.asarray(box_ltwh, dtype=np.float64)
    return np.array([l + w / 2.0, t + h / 2.0, w * h, w / h])


def usr_to_ltwh(usr: np.ndarray) -> np.ndarray:
    """(4,) ``u, v, s, r`` -> (4,) ``left, top, width, height``; NaN where area or ratio <= 0."""
    u, v, s, r = np.asarray(usr, dtype=np.float64)[:4]
    if not (s > 0 and r > 0):
        return np.full(4, np.nan)
    w = np.sqrt(s * r)
    h = s / w
    return np.array([u - w / 2.0, v - h / 2.0, w, h])


class BoxKalmanFilter:
    """SORT's KF-2D for one track, started from its first box (4,) ``ltwh`` (pixels)."""

    def __init__(self, box_ltwh: np.ndarray) -> None:
        kf = KalmanFilter(dim_x=7, dim_z=4)
        kf.F = np.eye(7)
        kf.F[0, 4] = kf.F[1, 5] = kf.F[2, 6] = 1.0  # constant velocity, one frame per step
        kf.H = np.eye(4, 7)
        # SORT's tuning: area and ratio measurements noisier than the centre; unobserved initial
        # velocities very uncertain; small process noise on velocities, smallest on area rate.
        kf.R[2:, 2:] *= 10.0
        kf.P[4:, 4:] *= 1000.0
        kf.P *= 10.0
        kf.Q[-1, -1] *= 0.01
        kf.Q[4:, 4:] *= 0.01
        kf.x[:4, 0] = ltwh_to_usr(box_ltwh)
        self.kf = kf

    def predict(self, freeze_scale: bool = False) -> np.ndarray:
        """Advance one frame; returns the predicted (4,) ``ltwh`` (NaN if the area collapsed).
        ``freeze_scale`` zeroes the area rate first (ByteTrack does so for lost tracks)."""
        x = self.kf.x
        if freeze_scale or x[2, 0] + x[6, 0] <= 0:  # SORT: never predict a negative area
            x[6, 0] = 0.0
        self.kf.predict()
        return self.box_ltwh

    def update(self, box_ltwh: np.ndarray) -> None:
        """Correct with an observed (4,) ``ltwh`` box."""
        self.kf.update(ltwh_to_usr(box_ltwh))

    def move_centre(self, centre_uv: np.ndarray, scale: float = 1.0, centre_std: float = 0.0) -> None:
        """Re-anchor the state at ``centre_uv`` (2,) pixels with the box's linear size times
        ``scale``, from a prediction that knows the camera's motion (:mod:`ego_motion`). The
        centre and area velocities are zeroed: the image motion they learnt was mostly the
        camera's, which the new anchor already accounts for; carried on, it would push the next
        prediction off again. ``centre_std`` (pixels) is the new anchor's own uncertainty, added
        to the centre's variance so the next update weighs the detection accordingly."""
        x = self.kf.x
        x[0, 0], x[1, 0] = float(centre_uv[0]), float(centre_uv[1])
        x[2, 0] *= float(scale) ** 2  # area; the aspect ratio is kept
        x[4:, 0] = 0.0
        self.kf.P[0, 0] += centre_std**2
        self.kf.P[1, 1] += centre_std**2

    @property
    def box_ltwh(self) -> np.ndarray:
        """(4,) current state as ``ltwh``."""
        return usr_to_ltwh(self.kf.x[:4, 0])


class StaticBox:
    """The "no motion model" ablation: predicts that the box stays where it was last seen."""

    def __init__(self, box_ltwh: np.ndarray) -> None:
        self._box = np.asarray(box_ltwh, dtype=np.float64).copy()

    def predict(self, freeze_scale: bool = False) -> np.ndarray:
        return self.box_ltwh

    def update(self, box_ltwh: np.ndarray) -> None:
        self._box = np.asarray(box_ltwh, dtype=np.float64).copy()

    def move_centre(self, centre_uv: np.ndarray, scale: float = 1.0, centre_std: float = 0.0) -> None:
        """Move the box's centre to ``centre_uv`` (2,), its size times ``scale`` (no covariance here)."""
        w, h = self._box[2:] * float(scale)
        self._box = np.array([centre_uv[0] - w / 2.0, centre_uv[1] - h / 2.0, w, h])

    @property
    def box_ltwh(self) -> np.ndarray:
        return self._box.copy()


class PointKalmanFilter:
    """KF-3D for one track's root: state ``[x, y, z, dx, dy, dz]`` (world, metres, metres/second).

    ``dt``: seconds per frame. ``measurement_std_m``: noise of an observed root (monocular depth
    is the weak part); ``acceleration_std``: (m/s^2) how quickly a person changes velocity;
    ``initial_velocity_std``: (m/s) prior on the unobserved starting velocity.
    """

    def __init__(
        self,
        root_world: np.ndarray,
        dt: float,
        measurement_std_m: float,
        acceleration_std: float,
        initial_velocity_std: float,
    ) -> None:
        if not dt > 0:
            raise ValueError(f"PointKalmanFilter: dt must be > 0 seconds, got {dt}")
        kf = KalmanFilter(dim_x=6, dim_z=3)
        kf.F = np.eye(6)
        kf.F[:3, 3:] = dt * np.eye(3)
        kf.H = np.eye(3, 6)
        kf.R = measurement_std_m**2 * np.eye(3)
        kf.Q = Q_discrete_white_noise(dim=2, dt=dt, var=acceleration_std**2, block_size=3, order_by_dim=False)
        kf.P = np.diag([measurement_std_m**2] * 3 + [initial_velocity_std**2] * 3)
        kf.x[:3, 0] = np.asarray(root_world, dtype=np.float64)
        self.kf = kf

    def predict(self) -> np.ndarray:
        """Advance one frame; returns the predicted (3,) root."""
        self.kf.predict()
        return self.position

    def update(self, root_world: np.ndarray) -> None:
        """Correct with an observed (3,) root (world, metres)."""
        self.kf.update(np.asarray(root_world, dtype=np.float64))

    @property
    def position(self) -> np.ndarray:
        """(3,) current root estimate."""
        return self.kf.x[:3, 0].copy()


def roots_camera_to_world(roots_cam: np.ndarray, T_world_cam: np.ndarray) -> np.ndarray:
    """(N, 3) roots in an OpenCV camera frame -> (N, 3) world, with ``T_world_cam`` (4, 4)
    (from the ``camera_poses`` product; ``p_world = T_world_cam @ p_cam``). NaN rows stay NaN."""
    roots = np.asarray(roots_cam, dtype=np.float64).reshape(-1, 3)
    T = np.asarray(T_world_cam, dtype=np.float64)
    if T.shape != (4, 4):
        raise ValueError(f"roots_camera_to_world: T_world_cam must be 4x4, got {T.shape}")
    return roots @ T[:3, :3].T + T[:3, 3]
