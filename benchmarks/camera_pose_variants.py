"""One camera-pose solve of a clip under settings overrides, scored against its gt/, with each
exo camera's error split along the ring (docs/camera-poses.md, "Known limitation").

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/camera_pose_variants.py data_samples/fencing_s02 \
        '{"ba_floor_rounds": 8, "ba_floor_stop_deg": 0.005, "ba_floor_stop_m": 0.001}'

Prints one JSON line (the eval keys, the device scales, the floor rounds' figures, seconds), then
a table per exo camera after the eval's rig alignment: rotation error, centre error, and the
centre error's components along the optical axis, up (z), radial and tangential to the ring
(horizontal, about the exo cameras' centroid). A tangential error far larger than the others,
with a small rotation error, is the translation / rotation ambiguity of a camera whose points lie
at one depth.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time

import numpy as np

from eh_core.calibration.settings import CameraPosesSettings
from eh_core.calibration.solve import solve_camera_poses_with_report
from eh_core.camera_poses import STATIC_FRAME, camera_poses_from_ground_truth
from eh_core.evaluation.camera_poses import camera_pose_errors, evaluate_camera_poses


def ring_components(estimated, clip: str) -> list[dict]:
    """Per exo camera: errors after the eval's alignment, the centre error split (m)."""
    errors = camera_pose_errors(estimated, clip)
    S = errors["similarity"]
    gt = camera_poses_from_ground_truth(clip)
    index = estimated._index()
    exo_rows = [i for i, f in enumerate(gt.frame) if f == STATIC_FRAME]
    centroid = gt.T_world_cam[exo_rows][:, :3, 3].mean(axis=0)
    rows = []
    for i in exo_rows:
        view = str(gt.view[i])
        j = index.get((view, STATIC_FRAME))
        if j is None:
            rows.append({"camera": view, "registered": False})
            continue
        centre_gt = gt.T_world_cam[i][:3, 3]
        d = S.apply(estimated.T_world_cam[j][:3, 3]) - centre_gt
        radial = (centre_gt - centroid)[:2] / np.linalg.norm((centre_gt - centroid)[:2])
        rows.append({"camera": view, "rotation_deg": float(errors["rotation_deg"][i]),
                     "position_m": float(np.linalg.norm(d)),
                     "along_axis_m": float(d @ gt.T_world_cam[i][:3, 2]), "up_m": float(d[2]),
                     "radial_m": float(d[:2] @ radial),
                     "tangential_m": float(d[0] * -radial[1] + d[1] * radial[0])})
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("clip")
    parser.add_argument("settings", nargs="?", default="{}", help="JSON overrides of CameraPosesSettings")
    args = parser.parse_args()
    overrides = json.loads(args.settings)
    start, cpu_start = time.perf_counter(), time.process_time()
    poses, report = solve_camera_poses_with_report(args.clip, dataclasses.replace(CameraPosesSettings(), **overrides))
    seconds, cpu_seconds = time.perf_counter() - start, time.process_time() - cpu_start
    figures = evaluate_camera_poses(poses, args.clip)
    floor = {k: v for k, v in report.bundle_adjustment.items() if k.startswith("ring_")}
    print(json.dumps({"clip": args.clip, "settings": overrides, "seconds": round(seconds, 1),
                      "cpu_seconds": round(cpu_seconds, 1),
                      **{k: round(float(v), 5) for k, v in figures.items()},
                      "device_scale": {d: round(s, 5) for d, s in report.device_scale.items()},
                      "floor_rounds": floor}, default=str))
    print("| camera | rot. deg | pos. cm | along axis | up | radial | tangential |")
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: |")
    for row in ring_components(poses, args.clip):
        if not row.get("registered", True):
            print(f"| {row['camera']} | not registered | | | | | |")
            continue
        print(f"| {row['camera']} | {row['rotation_deg']:.3f} | {100 * row['position_m']:.1f} | "
              f"{100 * row['along_axis_m']:.1f} | {100 * row['up_m']:.1f} | {100 * row['radial_m']:.1f} | "
              f"{100 * row['tangential_m']:.1f} |")


if __name__ == "__main__":
    main()
