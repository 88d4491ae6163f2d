"""Generate synthetic clips on demand and print what they took and how hard they are.

    .venv/bin/python benchmarks/synth_clips.py                       # bench-size tagging + fencing
    .venv/bin/python benchmarks/synth_clips.py --size sample --frames 60 --exo 6
    .venv/bin/python benchmarks/synth_clips.py --scenes volleyball --people 4 --exo 12 --frames 200
    .venv/bin/python benchmarks/synth_clips.py --describe data_samples/tagging_s01 data_samples/fencing_s02

Clips go to ``--out`` (default ``build/synth_bench/``, ignored by git; not committed). Two
tables: seconds per stage (wall and CPU; ``eh_core.synth.capture`` lists the stages) with image
count and bytes, and the clip's difficulty measured on its ground truth (truncated / occluded
person-views, people leaving and re-entering views, box heights, head yaw rates).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from eh_core.capture.groundtruth import read_ground_truth  # noqa: E402
from eh_core.synth.capture import FPS, SCENE_CONFIG, CaptureStats, write_capture  # noqa: E402
from eh_core.synth.people import simulate_people  # noqa: E402

STAGES = ("people", "setup", "render", "encode", "vio", "tables")


def generate(out: Path, scene: str, seed: int, frames: int, people: int, exo: int, size: str) -> CaptureStats:
    stats = CaptureStats()
    with stats.stage("people"):
        motions = simulate_people(scene, people, frames, FPS, seed)
    arguments = dict(scene=scene, seed=seed, frames=frames, people=people, exo=exo, size=size, split="test")
    write_capture(out, scene, seed, motions, exo=exo, size=size, split="test", arguments=arguments, stats=stats)
    return stats


def difficulty(clip: Path) -> dict:
    gt = read_ground_truth(clip)
    b = gt.boxes2d
    exo = np.char.startswith(b.view.astype(str), "cam")
    height = (b.box_full[:, 3] - b.box_full[:, 1]).astype(np.float64)
    # Re-entries: a person seen in a view, then not, then seen again.
    reentries = 0
    frames = gt.frames
    for view in np.unique(b.view):
        for pid in gt.person_ids:
            seen = np.isin(frames, b.frame[(b.view == view) & (b.person_id == pid) & (b.visible_pixels > 0)])
            runs = np.flatnonzero(np.diff(seen.astype(int)) == 1)  # unseen -> seen
            reentries += int(runs.size - (0 if seen[0] else 1)) if seen.any() else 0
    yaw_rates = []
    for device in gt.devices.device:
        rows = np.flatnonzero(gt.device_poses.device == device)
        R = Rotation.from_matrix(gt.device_poses.T_world_head[rows][:, :3, :3])
        forward = R.apply([0.0, 0.0, 1.0])
        yaw = np.unwrap(np.arctan2(forward[:, 1], forward[:, 0]))
        yaw_rates.append(np.abs(np.diff(yaw)) * FPS)
    yaw = np.degrees(np.concatenate(yaw_rates)) if yaw_rates else np.zeros(1)
    return dict(
        rows=b.num_rows,
        truncated=float(b.truncated.mean()),
        occluded=float((b.visible_fraction < 0.5).mean()),
        hidden=float((b.visible_pixels == 0).mean()),
        reentries=reentries,
        h_exo=np.percentile(height[exo], [5, 95]) if exo.any() else np.zeros(2),
        h_ego=np.percentile(height[~exo], [5, 95]) if (~exo).any() else np.zeros(2),
        yaw_p99=float(np.percentile(yaw, 99)),
        yaw_max=float(yaw.max()),
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path(__file__).resolve().parents[1] / "build" / "synth_bench")
    parser.add_argument("--scenes", nargs="+", default=["tagging", "fencing"])
    parser.add_argument("--seed", type=int, default=11)
    parser.add_argument("--frames", type=int, default=120)
    parser.add_argument("--people", type=int, default=4)
    parser.add_argument("--exo", type=int, default=10)
    parser.add_argument("--size", default="bench")
    parser.add_argument("--describe", nargs="+", type=Path, metavar="CLIP",
                        help="only print the difficulty table of existing clips")
    args = parser.parse_args()
    if args.describe:
        print_difficulty(args.describe)
        return
    print(f"# {len(os.sched_getaffinity(0))} CPU cores available, load average "
          f"{os.getloadavg()[0]:.1f}; walls at +-{SCENE_CONFIG.half_width_m} m")
    print("| clip | frames | people | exo | size | " + " | ".join(f"{s} s (cpu)" for s in STAGES)
          + " | total s (cpu) | images | MB |")
    print("|" + " --- |" * (len(STAGES) + 8))
    clips = []
    for k, scene in enumerate(args.scenes):
        name = f"{scene}_b{args.seed + k:02d}"
        start = time.perf_counter()
        stats = generate(args.out / name, scene, args.seed + k, args.frames, args.people, args.exo, args.size)
        wall = time.perf_counter() - start
        cpu = sum(stats.cpu_seconds.values())
        cells = " | ".join(f"{stats.seconds.get(s, 0):.1f} ({stats.cpu_seconds.get(s, 0):.1f})" for s in STAGES)
        print(f"| {name} | {args.frames} | {args.people} | {args.exo} | {args.size} | {cells} | "
              f"{wall:.1f} ({cpu:.1f}) | {stats.images} | {stats.image_bytes / 1e6:.1f} |", flush=True)
        clips.append(args.out / name)
    print()
    print_difficulty(clips)


def print_difficulty(clips: list[Path]) -> None:
    print("| clip | person-views | truncated | occluded (<50 % visible) | fully hidden | re-entries | "
          "box height exo p5-p95 px | ego p5-p95 px | head yaw rate p99 / max deg/s |")
    print("|" + " --- |" * 9)
    for clip in clips:
        d = difficulty(clip)
        print(f"| {clip.name} | {d['rows']} | {d['truncated']:.0%} | {d['occluded']:.0%} | {d['hidden']:.0%} | "
              f"{d['reentries']} | {d['h_exo'][0]:.0f}-{d['h_exo'][1]:.0f} | {d['h_ego'][0]:.0f}-{d['h_ego'][1]:.0f} | "
              f"{d['yaw_p99']:.0f} / {d['yaw_max']:.0f} |")


if __name__ == "__main__":
    main()
