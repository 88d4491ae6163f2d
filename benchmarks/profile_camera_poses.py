"""cProfile of the camera-pose solve on one clip: the solve's own stage times, then the functions
with the most cumulative and own time.

    .venv/bin/python benchmarks/profile_camera_poses.py data_samples/tagging_s01 [--top 45]

Times are wall seconds under the profiler (docs/performance.md, "Profile").
"""

from __future__ import annotations

import argparse
import cProfile
import dataclasses
import pstats
import tempfile
from pathlib import Path

from eh_core.calibration.settings import CameraPosesSettings
from eh_core.calibration.solve import solve_camera_poses_with_report


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("clip", type=Path)
    ap.add_argument("--top", type=int, default=45)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="eh-profile-") as scratch:
        settings = dataclasses.replace(CameraPosesSettings(), scratch_root=scratch)
        profile = cProfile.Profile()
        profile.enable()
        _, report = solve_camera_poses_with_report(args.clip, settings)
        profile.disable()
    print("stage seconds:", {k: round(v, 1) for k, v in report.seconds.items()})
    pstats.Stats(profile).sort_stats("cumulative").print_stats(args.top)
    pstats.Stats(profile).sort_stats("tottime").print_stats(25)


if __name__ == "__main__":
    main()
