"""Articulated motion: joint angles (degrees, named degrees of freedom) -> Anny pose parameters.

A person's motion is a ``Plan`` (ground path, heading, jump lift, activity overlays, gaze target)
turned into per-frame named joint angles by ``locomotion`` (a gait cycle whose phase follows the
ground speed: hip/knee/ankle swing, arm swing, pelvis and shoulder counter-rotation, lean) and
``head_motion`` (gaze tracking plus fast look-around bursts), then into Anny ``local-ref``
rotation vectors by ``dofs_to_pose``.

Degrees of freedom (all in degrees, arrays of shape (T,)); "L"/"R" are the body's own sides:
    root_pitch (+ leans the whole body forward), root_roll (+ leans left), root_yaw (+ turns left)
    spine_pitch (+ bends forward), spine_roll (+ left), spine_yaw (+ turns the chest left)
    neck_pitch (+ looks down), neck_yaw (+ looks left), neck_roll (+ tilts left)
    hip_flex_S (+ thigh forward), hip_abd_S (+ thigh outward), hip_rot_S (+ toes outward)
    knee_S (+ flexes), ankle_S (+ toes up)
    sh_flex_S (+ arm forward/up; 0 = hanging), sh_abd_S (+ arm out sideways; 0 = at the side),
    sh_rot_S (+ rotates the upper arm outward about its axis), elbow_S (+ flexes; 0 = straight)

The Anny model frame has x = body's left, y = backward, z = up (see anny_body.py); the signs
below follow from it (a positive rotation about +x tilts a downward limb backward).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

SIDES = ("L", "R")

# Share of each bone in the spine / neck rotations (sums to 1): the lumbar spine bends least,
# and most head yaw happens at the upper cervical joints.
SPINE_SHARES = {"spine05": 0.15, "spine04": 0.2, "spine03": 0.2, "spine02": 0.2, "spine01": 0.25}
NECK_SHARES = {"neck01": 0.2, "neck02": 0.2, "neck03": 0.25, "head": 0.35}

DOF_NAMES = (
    ["root_pitch", "root_roll", "root_yaw", "spine_pitch", "spine_roll", "spine_yaw"]
    + ["neck_pitch", "neck_yaw", "neck_roll"]
    + [f"{d}_{s}" for s in SIDES for d in ("hip_flex", "hip_abd", "hip_rot", "knee", "ankle")]
    + [f"{d}_{s}" for s in SIDES for d in ("sh_flex", "sh_abd", "sh_rot", "elbow")]
)


def zero_dofs(num_frames: int) -> dict[str, np.ndarray]:
    return {name: np.zeros(num_frames) for name in DOF_NAMES}


@dataclass
class Plan:
    """What an activity decides for one person; shapes (T, ...) at the frame times.

    pos (T, 2) pelvis ground position, world metres; heading (T,) radians, the direction the
    pelvis faces (0 = +x, counter-clockwise); lift (T,) metres above ground contact (jumps);
    overlay: named DOFs (T,) added to the gait; gait_scale (T,) in [0, 1] damps the gait
    (stances that are not walking); gaze (T, 3) world point the person looks at, NaN = ahead;
    look_around: rate of fast look-around head bursts, per second; plant_feet: pivot and stride
    about the lower foot (people.py) rather than sliding it with the pelvis (off for footwork
    whose planted foot is not the lower one, such as fencing lunges).
    """

    pos: np.ndarray
    heading: np.ndarray
    lift: np.ndarray
    overlay: dict[str, np.ndarray] = field(default_factory=dict)
    gait_scale: np.ndarray | None = None
    gaze: np.ndarray | None = None
    look_around: float = 0.6
    plant_feet: bool = True


def smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def min_jerk(s: np.ndarray) -> np.ndarray:
    """Minimum-jerk profile 0 -> 1 over s in [0, 1] (peak rate 1.875 at s = 0.5)."""
    s = np.clip(s, 0.0, 1.0)
    return s**3 * (10.0 - 15.0 * s + 6.0 * s * s)


def bump(phase: np.ndarray, centre: float, sharpness: float) -> np.ndarray:
    """Periodic bump in [0, 1] peaking at ``centre`` (von Mises shape)."""
    return np.exp(sharpness * (np.cos(phase - centre) - 1.0))


def wrap_angle(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2.0 * np.pi) - np.pi


def triangle(phase: np.ndarray, sharpness: float = 0.97) -> np.ndarray:
    """Smoothed triangle wave in [-1, 1], +1 at phase pi/2: a thigh sweeping back at a constant
    rate through stance (so the planted foot keeps still) and swinging forward in swing."""
    return np.arcsin(sharpness * np.sin(phase)) / np.arcsin(sharpness)


def locomotion(plan: Plan, fps: float, leg_length: float) -> dict[str, np.ndarray]:
    """Gait DOFs from the ground motion: phase advances with speed / stride length.

    The thigh's sweep is sized to the stride: over the half cycle a foot is planted, the pelvis
    advances half a stride, so the thigh sweeps through 2 * asin(stride / (4 * leg_length)) and the
    planted foot stays (nearly) still. leg_length: hip joint to ankle, metres.
    """
    num_frames = len(plan.heading)
    dofs = zero_dofs(num_frames)
    vel = np.gradient(plan.pos, 1.0 / fps, axis=0) if num_frames > 1 else np.zeros((1, 2))
    speed = np.linalg.norm(vel, axis=1)
    fwd_dir = np.stack([np.cos(plan.heading), np.sin(plan.heading)], axis=1)
    left_dir = np.stack([-np.sin(plan.heading), np.cos(plan.heading)], axis=1)
    v_fwd = np.sum(vel * fwd_dir, axis=1)
    v_left = np.sum(vel * left_dir, axis=1)
    safe = np.maximum(speed, 1e-6)
    fwd_share, left_share = v_fwd / safe, v_left / safe

    # Stride length grows with speed: 1.45 m walking at 1.4 m/s; capped at 2.4 m (sprinting at
    # 4 m/s then takes ~100 strides/min, 200 steps/min) for an 0.85 m leg.
    stride = (leg_length / 0.85) * np.clip(0.75 + 0.5 * speed, 0.8, 2.4)
    phase = np.concatenate([[0.0], np.cumsum(2.0 * np.pi * 0.5 * (speed[1:] + speed[:-1]) / fps
                                              / (0.5 * (stride[1:] + stride[:-1])))])
    sweep = np.degrees(np.arcsin(np.clip(stride / (4.0 * leg_length), 0.0, 0.8)))
    scale = np.ones(num_frames) if plan.gait_scale is None else plan.gait_scale
    amp = smoothstep(speed / 0.6) * scale
    run = smoothstep((speed - 1.8) / 1.6)

    accel = np.gradient(v_fwd, 1.0 / fps) if num_frames > 1 else np.zeros(1)
    turn_rate = np.gradient(np.unwrap(plan.heading), 1.0 / fps) if num_frames > 1 else np.zeros(1)
    lean = (3.0 + 9.0 * run) * amp * np.clip(fwd_share, 0.0, 1.0) + np.clip(2.0 * accel, -10, 12)
    # Lean into turns: centripetal acceleration v * omega, roll = atan(a / g), capped at 25 deg.
    roll = np.clip(np.degrees(np.arctan2(v_fwd * turn_rate, 9.81)), -25, 25) * 0.6
    # Body lean follows the forces with a lag (zero-phase 0.12 s smoothing): no jerks at 20 fps.
    lean = _smooth_zero_phase(lean, fps, 0.12)
    dofs["root_pitch"] += lean
    dofs["root_roll"] += _smooth_zero_phase(roll, fps, 0.12)

    for side, offset, mirror in (("L", 0.0, 1.0), ("R", np.pi, -1.0)):
        ph = phase + offset
        swing = triangle(ph)  # +1: this thigh at its most forward (heel strike)
        # The thighs swing along the direction of travel: flexion for forward/backward travel,
        # abduction (this leg out, the other one in, never crossing far) for side steps.
        dofs[f"hip_flex_{side}"] += amp * (sweep * swing * fwd_share + 4.0 * run) + lean
        abd = sweep * swing * left_share * mirror
        dofs[f"hip_abd_{side}"] += amp * np.maximum(abd, -6.0)
        knee_swing = (55.0 + 45.0 * run) * bump(ph, -0.45, 2.5)
        knee_stance = (12.0 + 22.0 * run) * bump(ph, np.pi / 2 + 0.6, 4.0)
        dofs[f"knee_{side}"] += amp * (knee_swing + knee_stance) + 3.0
        dofs[f"ankle_{side}"] += amp * (
            -(14.0 + 12.0 * run) * bump(ph, -np.pi / 2 - 0.2, 4.0)
            + 8.0 * bump(ph, 0.2, 3.0) + 6.0 * bump(ph, np.pi, 3.0)
        )
        # Each arm swings with the opposite leg; running arms are bent near 90 deg.
        arm = -np.sin(ph)
        dofs[f"sh_flex_{side}"] += amp * ((14.0 + 32.0 * run) * arm * fwd_share + 8.0 * run)
        dofs[f"sh_abd_{side}"] += 6.0 + 6.0 * run * amp
        dofs[f"elbow_{side}"] += 18.0 + amp * (62.0 * run + (8.0 + 15.0 * run) * np.maximum(0.0, arm))
    left_swing = np.sin(phase)
    # Pelvis turns with the forward thigh, the chest counter-rotates.
    dofs["root_yaw"] += -amp * (5.0 + 5.0 * run) * left_swing * fwd_share
    dofs["spine_yaw"] += amp * (9.0 + 9.0 * run) * left_swing * fwd_share
    dofs["spine_pitch"] += 2.0 + 4.0 * run * amp
    return dofs


def look_around_yaw(rng: np.random.Generator, times: np.ndarray, rate: float) -> tuple[np.ndarray, np.ndarray]:
    """Fast head-yaw bursts (degrees, (T,)) and matching small pitch changes (T,).

    Each burst turns the head to an offset of 35-55 deg and back, along minimum-jerk profiles
    whose peak angular rate is drawn in 270-330 deg/s (people looking around reach 300 deg/s).
    The first burst starts within the first second so that every clip has some.
    """
    yaw = np.zeros_like(times)
    pitch = np.zeros_like(times)
    t = rng.uniform(0.1, 0.9)
    end = times[-1] if len(times) else 0.0
    sign = rng.choice([-1.0, 1.0])
    while t < end:
        amp = rng.uniform(35.0, 55.0) * sign
        sign = -sign if rng.random() < 0.7 else sign
        d_out = 1.875 * abs(amp) / rng.uniform(270.0, 330.0)
        d_back = 1.875 * abs(amp) / rng.uniform(200.0, 320.0)
        hold = rng.uniform(0.25, 0.9)
        dpitch = rng.uniform(-12.0, 12.0)
        go = min_jerk((times - t) / d_out)
        back = min_jerk((times - (t + d_out + hold)) / d_back)
        yaw += amp * (go - back)
        pitch += dpitch * (go - back)
        t += d_out + hold + d_back + rng.exponential(1.0 / max(rate, 1e-3))
    return yaw, pitch


def gaze_yaw(rel: np.ndarray) -> np.ndarray:
    """Head yaw (deg) towards a target at relative bearing ``rel`` (rad): up to +-45 deg, fading
    to 0 for targets behind (beyond 135 deg), continuous across +-180 deg."""
    deg = np.degrees(wrap_angle(rel))
    behind = np.clip((180.0 - np.abs(deg)) / 45.0, 0.0, 1.0)
    return np.clip(deg, -45.0, 45.0) * behind


MAX_HEAD_YAW_RATE = 360.0  # deg/s, world frame; look-around bursts alone peak at 270-330


def head_motion(rng: np.random.Generator, plan: Plan, fps: float, eye_height: float,
                dofs: dict[str, np.ndarray]) -> None:
    """Adds neck DOFs (in place): track the gaze target, plus look-around bursts.

    The head's yaw in the world (body heading + head yaw) is rate-limited to MAX_HEAD_YAW_RATE so
    that bursts during sharp body turns stay human. The neck compensates the pelvis/chest gait
    rotations so the head stays steady; yaw beyond the neck's +-75 deg goes to the chest (up to
    30 deg more).
    """
    num_frames = len(plan.heading)
    times = np.arange(num_frames) / fps
    target_yaw = np.zeros(num_frames)
    target_pitch = np.zeros(num_frames)
    if plan.gaze is not None:
        has = np.all(np.isfinite(plan.gaze), axis=1)
        delta = np.where(has[:, None], plan.gaze[:, :2] - plan.pos, 1.0)
        yaw = gaze_yaw(np.arctan2(delta[:, 1], delta[:, 0]) - plan.heading)
        dist = np.maximum(np.linalg.norm(delta, axis=1), 0.5)
        gaze_z = np.where(has, plan.gaze[:, 2], eye_height)
        pitch = -np.degrees(np.arctan2(gaze_z - eye_height - plan.lift, dist))
        target_yaw = np.where(has, yaw, 0.0)
        target_pitch = np.where(has, np.clip(pitch, -35.0, 35.0), 0.0)
        target_yaw = _smooth_zero_phase(target_yaw, fps, 0.15)
        target_pitch = _smooth_zero_phase(target_pitch, fps, 0.2)
    burst_yaw, burst_pitch = look_around_yaw(rng, times, plan.look_around)
    heading_deg = np.degrees(np.unwrap(plan.heading))
    world_yaw = _rate_limit(heading_deg + target_yaw + burst_yaw, MAX_HEAD_YAW_RATE / fps)
    slow_pitch = 6.0 * np.sin(2 * np.pi * times / rng.uniform(3.0, 6.0) + rng.uniform(0, 2 * np.pi))
    want_yaw = world_yaw - heading_deg - dofs["root_yaw"] - dofs["spine_yaw"]
    excess = np.clip(want_yaw - np.clip(want_yaw, -75.0, 75.0), -30.0, 30.0)
    dofs["spine_yaw"] += excess
    dofs["neck_yaw"] += want_yaw - excess
    dofs["neck_pitch"] += (target_pitch + burst_pitch + slow_pitch + 4.0
                           - 0.5 * dofs["spine_pitch"] - 0.7 * dofs["root_pitch"])


def _rate_limit(x: np.ndarray, max_step: float) -> np.ndarray:
    out = np.empty_like(x)
    acc = x[0] if len(x) else 0.0
    for i, v in enumerate(x):  # a slew-rate limiter is a recurrence; numpy has no scan
        acc = acc + np.clip(v - acc, -max_step, max_step)
        out[i] = acc
    return out


def _smooth_zero_phase(x: np.ndarray, fps: float, tau: float) -> np.ndarray:
    """First-order low-pass with time constant tau, run forward then backward (no lag)."""
    return _smooth(_smooth(x, fps, tau)[::-1], fps, tau)[::-1]


def _smooth(x: np.ndarray, fps: float, tau: float) -> np.ndarray:
    alpha = 1.0 - np.exp(-1.0 / (fps * tau))
    out = np.empty_like(x)
    acc = x[0] if len(x) else 0.0
    for i, v in enumerate(x):  # a first-order filter is a recurrence; numpy has no scan
        acc = acc + alpha * (v - acc)
        out[i] = acc
    return out


def dofs_to_pose(dofs: dict[str, np.ndarray], bone_labels: tuple[str, ...],
                 forearm_dirs: np.ndarray, upperarm_dirs: np.ndarray) -> np.ndarray:
    """(T, B, 3) float32 Anny ``local-ref`` rotation vectors from named DOFs (degrees).

    forearm_dirs / upperarm_dirs: (2, 3) unit rest directions (left, right) of the forearm and
    upper arm in the model frame, from anny_body.neutral_landmarks: they give the elbow's hinge
    axis and the A-pose angle the shoulder starts from.
    """
    num_frames = len(next(iter(dofs.values())))
    pose = np.zeros((num_frames, len(bone_labels), 3))
    index = {name: i for i, name in enumerate(bone_labels)}
    rad = {k: np.radians(v) for k, v in dofs.items()}

    def put(bone: str, rot: Rotation) -> None:
        pose[:, index[bone]] = rot.as_rotvec()

    def euler(seq: str, *angles: np.ndarray) -> Rotation:
        return Rotation.from_euler(seq, np.stack(angles, axis=1))

    # Intrinsic "ZYX": R = Rz(yaw) Ry(roll) Rx(pitch); +x rotation tilts the top forward (-y).
    put("root", euler("ZYX", rad["root_yaw"], rad["root_roll"], rad["root_pitch"]))
    for bone, share in SPINE_SHARES.items():
        put(bone, euler("ZYX", share * rad["spine_yaw"], share * rad["spine_roll"],
                        share * rad["spine_pitch"]))
    for bone, share in NECK_SHARES.items():
        put(bone, euler("ZYX", share * rad["neck_yaw"], share * rad["neck_roll"],
                        share * rad["neck_pitch"]))
    for k, side in enumerate(SIDES):
        mirror = 1.0 if side == "L" else -1.0  # left limbs lie at +x
        # Hip: flexion swings the thigh forward (-y), i.e. a negative rotation about +x.
        put(f"upperleg01.{side}", euler("ZYX", mirror * rad[f"hip_rot_{side}"],
                                        -mirror * rad[f"hip_abd_{side}"], -rad[f"hip_flex_{side}"]))
        put(f"lowerleg01.{side}", euler("X", rad[f"knee_{side}"]))
        put(f"foot.{side}", euler("X", -rad[f"ankle_{side}"]))
        # Shoulder: from the A-pose, first bring the arm to the side (about y), then abduct back
        # out by sh_abd and flex it forward about the body's lateral axis.
        rest_angle = np.arctan2(abs(upperarm_dirs[k, 0]), -upperarm_dirs[k, 2])
        adduct = mirror * (rest_angle - rad[f"sh_abd_{side}"])
        # External rotation of the upper arm about its own (rest) long axis, applied first.
        twist = Rotation.from_rotvec(-mirror * rad[f"sh_rot_{side}"][:, None] * upperarm_dirs[k])
        put(f"upperarm01.{side}", euler("XY", -rad[f"sh_flex_{side}"], adduct) * twist)
        # Elbow: hinge axis such that flexion moves the forearm towards the front (-y); the A-pose
        # elbow is already bent (rest_flex, ~40 deg), so the DOF is measured from a straight arm.
        axis = np.cross(forearm_dirs[k], [0.0, -1.0, 0.0])
        axis /= np.linalg.norm(axis)
        rest_flex = np.arccos(np.clip(np.dot(forearm_dirs[k], upperarm_dirs[k]), -1.0, 1.0))
        put(f"lowerarm01.{side}",
            Rotation.from_rotvec((rad[f"elbow_{side}"] - rest_flex)[:, None] * axis))
    return pose.astype(np.float32)
