"""People of a synthetic capture: Anny bodies with activity-like, articulated motion.

``simulate_people`` draws one phenotype per person, plans their activity (activities.py), turns the
plan into joint angles (motion.py), poses Anny over all frames in batched forward passes (64 frames
each), places the body on the ground and pins the planted foot. Every person wears Aria
glasses: ``T_world_head`` is the posed ``head`` bone carried by a fixed offset to the glasses'
bridge, so the glasses move rigidly with the head (fast look-around bursts included).

World: metres, z up, ground z = 0, play area centred on the origin. Body frame (``root``): Anny's
model frame (x = body's left, y = backward, z = up; origin at the pelvis) placed in the world.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from eh_core.synth import anny_body
from eh_core.synth.activities import BODY_MARGIN_M, PLANNERS
from eh_core.synth.motion import dofs_to_pose, head_motion, locomotion

SCENES: tuple[str, ...] = tuple(PLANNERS)
J_LEFT_ANKLE, J_RIGHT_ANKLE = anny_body.COCO17.index("left_ankle"), anny_body.COCO17.index("right_ankle")


@dataclass(frozen=True)
class PersonMotion:
    """One simulated person over T frames (see module docstring for the frames)."""

    person_id: int  # 0..P-1; the wearer of device aria{person_id+1:02d}
    phenotype: dict[str, float]  # Anny phenotype values (gender, age, muscle, weight, height, proportions)
    pose: np.ndarray  # (T, B, 3) float32 Anny local-ref rotation vectors, B = len(anny_body.bone_labels())
    root: np.ndarray  # (T, 4, 4) float64 T_world_body applied to the posed model
    vertices: np.ndarray  # (T, V, 3) float32 world, metres, z up
    faces: np.ndarray  # (F, 3) int32, shared by all frames
    joints: np.ndarray  # (T, 17, 3) float64 COCO-17 world joints from Anny's keypoint regressor
    T_world_head: np.ndarray  # (T, 4, 4) glasses' bridge; x right, y down, z gaze forward
    height_m: float  # standing height of the unposed body, top of head to soles


def _rng(seed: int, scene: str, stream: str) -> np.random.Generator:
    # crc32, not hash(): Python salts str hashes per process, which would break determinism.
    return np.random.default_rng([int(seed), zlib.crc32(scene.encode()), zlib.crc32(stream.encode())])


def draw_phenotypes(rng: np.random.Generator, num_people: int) -> list[dict[str, float]]:
    """Varied adults and teens: gender, age, weight, muscle, proportions drawn, then Anny's height
    parameter solved so the standing height matches a height drawn from sex/age-typical ranges
    (Anny's height parameter alone spans ~1.2-2.5 m, too wide to draw uniformly)."""
    drawn, targets = [], []
    for _ in range(num_people):
        female = rng.random() < 0.5
        gender = float(np.clip(rng.normal(0.9 if female else 0.1, 0.08), 0.0, 1.0))
        teen = rng.random() < 0.2
        age = float(rng.uniform(0.50, 0.60) if teen else rng.uniform(0.62, 0.90))
        drawn.append({
            "gender": gender,
            "age": age,
            "muscle": float(rng.uniform(0.3, 0.8)),
            "weight": float(rng.uniform(0.25, 0.75)),
            "proportions": float(rng.uniform(0.3, 0.7)),
        })
        mean, sd = (1.65, 0.06) if female else (1.78, 0.065)  # adult stature, metres
        if teen:
            mean -= 0.04
        targets.append(float(np.clip(rng.normal(mean, sd), 1.50, 1.98)))
    return _with_height_parameters(drawn, targets)


def _with_height_parameters(phenotypes: list[dict[str, float]], targets_m: list[float]) -> list[dict[str, float]]:
    """Adds to each phenotype the Anny height parameter in [0, 1] whose standing height is the
    target (grid of 11 values in one batched forward + linear interpolation: the standing height
    is monotonic in the parameter)."""
    if not phenotypes:
        return []
    grid = np.linspace(0.0, 1.0, 11)
    batch = [{**p, "height": float(g)} for p in phenotypes for g in grid]
    heights = anny_body.standing_heights(anny_body.neutral_bodies(batch)[0]).reshape(len(phenotypes), -1)
    return [{**p, "height": float(np.round(np.interp(target, h, grid), 4))}
            for p, target, h in zip(phenotypes, targets_m, heights)]


def _world_from_model(root: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(T, N, 3) world points from model-frame points (T, N, 3) and T_world_body (T, 4, 4)."""
    return np.matmul(points, root[:, :3, :3].transpose(0, 2, 1)) + root[:, None, :3, 3]


def _body_to_world(points_model: np.ndarray, root: np.ndarray) -> np.ndarray:
    return _world_from_model(root, points_model).astype(np.float32)


def _plant_feet(root: np.ndarray, keypoints_model: np.ndarray, lift: np.ndarray, fps: float,
                tau_s: float = 0.4, max_shift_m: float = 0.3) -> np.ndarray:
    """Shifts the root (T, 4, 4) over the ground so the planted foot does not skate.

    The planted foot is the lower ankle; while it stays the lower one (and nobody is airborne),
    the pelvis is moved by minus the ankle's ground displacement, so turning and striding pivot
    about the foot instead of the pelvis. The shift decays with time constant tau_s (and is capped)
    so the person still follows the planned path; what remains is a slow slide of
    shift * (1 - exp(-dt / tau_s)) per frame.
    """
    ankles = _world_from_model(root, keypoints_model[:, [J_LEFT_ANKLE, J_RIGHT_ANKLE]])
    decay = np.exp(-1.0 / (fps * tau_s))
    out = root.copy()
    shift = np.zeros(2)
    # An ankle is on the ground when within 3 cm of its lowest height in the clip.
    grounded = ankles[..., 2] <= ankles[..., 2].min(axis=0) + 0.03
    for t in range(1, len(root)):  # the shift is a recurrence over frames
        low = np.argmin(ankles[t, :, 2])
        step = ankles[t, low, :2] - ankles[t - 1, low, :2]
        planted = grounded[t, low] and grounded[t - 1, low] and lift[t] <= 0.0 and lift[t - 1] <= 0.0
        # A planted foot that moves faster than 3 m/s is a swing foot caught at the transition.
        if planted and np.hypot(*step) * fps < 3.0:
            shift = shift - step
        shift = shift * decay
        norm = np.hypot(*shift)
        if norm > max_shift_m:
            shift *= max_shift_m / norm
        out[t, :2, 3] += shift
    return out


def rebuild_vertices(phenotype: dict[str, float], pose: np.ndarray, root: np.ndarray) -> np.ndarray:
    """(T, V, 3) float32 world vertices from the stored parameters; equal to PersonMotion.vertices."""
    pose = np.asarray(pose)
    root = np.asarray(root, dtype=np.float64)
    if root.shape != (len(pose), 4, 4):
        raise ValueError(f"root must have shape ({len(pose)}, 4, 4), got {root.shape}")
    verts, _, _ = anny_body.posed_model(phenotype, pose)
    return _body_to_world(verts, root)


def simulate_people(scene: str, num_people: int, num_frames: int, fps: float, seed: int,
                    area_size_m: float = 8.0) -> list[PersonMotion]:
    """Simulates ``num_people`` people doing ``scene`` for ``num_frames`` frames at ``fps``.

    Deterministic in its arguments. Pelvises stay within +-(area_size_m / 2 - 0.7 m), so bodies
    stay inside +-area_size_m / 2. Takes ~3-12 s for 4 people x 60 frames on 2 shared cores
    (dominated by Anny's forward pass), plus ~5 s to import and load Anny once per process.
    """
    if scene not in PLANNERS:
        raise ValueError(f"unknown scene {scene!r}; known scenes: {SCENES}")
    if not 1 <= num_people <= 8:
        raise ValueError(f"num_people must be in 1..8, got {num_people}")
    if num_frames < 1 or fps <= 0 or area_size_m < 3.0:
        raise ValueError(f"need num_frames >= 1, fps > 0, area_size_m >= 3, got {num_frames}, {fps}, "
                         f"{area_size_m}")
    phenotypes = draw_phenotypes(_rng(seed, scene, "phenotypes"), num_people)
    neutral_verts, neutral_bones = anny_body.neutral_bodies(phenotypes)
    heights = anny_body.standing_heights(neutral_verts)
    plans = PLANNERS[scene](_rng(seed, scene, "plan"), num_people, num_frames, fps, area_size_m)
    labels = anny_body.bone_labels()
    faces = anny_body.faces()
    people = []
    for pid, (pheno, plan, height) in enumerate(zip(phenotypes, plans, heights)):
        marks = anny_body.neutral_landmarks(neutral_verts[pid], neutral_bones[pid])
        dofs = locomotion(plan, fps, leg_length=marks["leg_length"])
        for name, value in plan.overlay.items():
            dofs[name] = dofs[name] + value
        head_motion(_rng(seed, scene, f"head{pid}"), plan, fps, marks["eye_height"], dofs)
        pose = dofs_to_pose(dofs, labels, marks["arm_dirs"], marks["upperarm_dirs"])
        verts_m, bones_m, kps_m = anny_body.posed_model(pheno, pose)
        root = np.tile(np.eye(4), (num_frames, 1, 1))
        # Anny faces -y; a heading psi (world forward (cos psi, sin psi)) is a turn by psi + 90 deg.
        root[:, :3, :3] = Rotation.from_euler("z", (plan.heading + np.pi / 2)[:, None]).as_matrix()
        root[:, :2, 3] = plan.pos
        # Ground contact: the lowest vertex touches z = 0 (rotation about z keeps heights).
        root[:, 2, 3] = -verts_m[:, :, 2].min(axis=1) + plan.lift
        if plan.plant_feet:
            root = _plant_feet(root, kps_m, plan.lift, fps)
            limit = area_size_m / 2.0 - BODY_MARGIN_M
            root[:, :2, 3] = np.clip(root[:, :2, 3], -limit, limit)
        vertices = _body_to_world(verts_m, root)
        joints = _world_from_model(root, kps_m)
        # The glasses ride on the head bone: their pose relative to it is fixed, taken from the
        # neutral body, where the head frame looks straight ahead (model -y) from the bridge.
        T_model_bridge = np.eye(4)
        T_model_bridge[:3, :3] = anny_body.R_MODEL_HEADCAM
        T_model_bridge[:3, 3] = marks["bridge"]
        T_bone_bridge = np.linalg.inv(marks["head_pose"]) @ T_model_bridge
        T_world_head = root @ bones_m[:, labels.index("head")] @ T_bone_bridge
        people.append(PersonMotion(
            person_id=pid, phenotype=dict(pheno), pose=pose, root=root, vertices=vertices,
            faces=faces, joints=joints, T_world_head=T_world_head, height_m=float(height),
        ))
    return people
