"""The wearers' faces against a clip's camera poses (docs/camera-poses.md, "Fourth pass"): the
gt-free ``face_agreement`` figures of gt's poses, of our solve's, and of gt's exo poses put into
the solve's world (its own ego trajectories held), plus how rigid the face keypoints are to the
glasses in gt (their spread in the device frame).

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/face_diagnosis.py data_samples/fencing_s02 [JSON]

``JSON``: overrides of CameraPosesSettings for the solve. If gt's exo poses in the solve's world
read at the noise level (1.18) and the solve's do not, the devices' trajectories are right and the
exo cameras are off them.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import numpy as np

from eh_core.calibration.settings import CameraPosesSettings
from eh_core.calibration.solve import solve_camera_poses_with_report
from eh_core.calibration.wearer_faces import FACE_KEYPOINTS, Skeletons, face_agreement
from eh_core.camera_poses import STATIC_FRAME, camera_poses_from_ground_truth
from eh_core.cameras.transforms import invert_rigid
from eh_core.capture.estimates import read_keypoints2d
from eh_core.capture.groundtruth import read_ground_truth
from eh_core.evaluation.camera_poses import camera_pose_errors


def gt_exo_in(estimated, gt, S_est_to_gt):
    """``estimated`` with every exo camera replaced by gt's, mapped into the estimate's world."""
    T = estimated.T_world_cam.copy()
    gt_index = gt._index()
    for i in np.flatnonzero(estimated.frame == STATIC_FRAME):
        T_gt = gt.T_world_cam[gt_index[(str(estimated.view[i]), STATIC_FRAME)]]
        T[i] = invert_rigid(S_est_to_gt.inverse().apply_to_poses(invert_rigid(T_gt)[None])[0])
    return dataclasses.replace(estimated, T_world_cam=T)


def face_rigidity_mm(clip: Path) -> float:
    """The largest spread (std, mm) of a face keypoint in its wearer's device frame over the clip (gt)."""
    gt = read_ground_truth(clip)
    worst = 0.0
    for person, device in zip(gt.persons.person_id, gt.persons.device):
        rows = np.flatnonzero(gt.joints3d.person_id == person)
        dev = np.flatnonzero(gt.device_poses.device == device)
        by_frame = {int(f): k for k, f in zip(dev, gt.device_poses.frame[dev])}
        rows = [r for r in rows if int(gt.joints3d.frame[r]) in by_frame]
        T = invert_rigid(np.stack([gt.device_poses.T_world_device[by_frame[int(gt.joints3d.frame[r])]] for r in rows]))
        J = np.asarray(gt.joints3d.joints)[rows][:, list(FACE_KEYPOINTS)]
        local = np.einsum("tij,tkj->tki", T[:, :3, :3], J) + T[:, None, :3, 3]
        worst = max(worst, float(local.std(axis=0).max() * 1000))
    return worst


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("clip", type=Path)
    parser.add_argument("settings", nargs="?", default="{}", help="JSON overrides of CameraPosesSettings")
    args = parser.parse_args()
    gt = camera_poses_from_ground_truth(args.clip)
    exo = sorted({str(v) for v, f in zip(gt.view, gt.frame) if f == STATIC_FRAME})
    skeletons = Skeletons.from_keypoints2d(read_keypoints2d(args.clip), exo)
    estimated, _ = solve_camera_poses_with_report(
        args.clip, dataclasses.replace(CameraPosesSettings(), **json.loads(args.settings)))
    S = camera_pose_errors(estimated, args.clip)["similarity"]
    rows = {"gt": gt, "solve": estimated, "gt exo in the solve's world": gt_exo_in(estimated, gt, S)}
    print(f"face keypoints' largest spread in the device frame (gt): {face_rigidity_mm(args.clip):.3f} mm")
    print("| poses | all | " + " | ".join(exo) + " |\n|---|---:|" + "---:|" * len(exo))
    for label, poses in rows.items():
        f = face_agreement(poses, skeletons)
        cells = " | ".join(f"{f.get(f'face_error_median_sigmas_{c}', float('nan')):.3f}" for c in exo)
        print(f"| {label} | {f['face_error_median_sigmas']:.3f} | {cells} |")


if __name__ == "__main__":
    main()
