"""Pose2Sim's own calibration conversion + triangulation on a prepared project folder.

Run with the Python of a separate venv that has PyPI ``pose2sim`` (never the project's venv):
    /work/venvs/pose2sim/bin/python benchmarks/pose2sim_reference.py PROJECT_DIR
PROJECT_DIR holds ``Config.toml`` (the demo's), ``calibration/*.qca.txt`` and
``pose/camNN_json/*.json`` (OpenPose JSON, written by benchmarks/pose2sim_demo.py). Pose2Sim
converts the Qualisys file into ``calibration/Calib_qualisys.toml`` and writes its 3D joints to
``pose-3d/*.trc``. Settings changed from the demo's Config.toml (printed): COCO-17 input, every
frame, no interpolation or gap filling, so its raw triangulation is compared; everything else
(likelihood 0.3, reprojection threshold 15 px, at least 2 cameras) is Pose2Sim's default.
This file imports nothing from the project.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import rtoml as toml
from Pose2Sim import Pose2Sim

OVERRIDES = {
    ("project", "frame_range"): "all",
    ("project", "multi_person"): False,
    ("pose", "pose_model"): "COCO_17",
    ("triangulation", "interpolation"): "none",
    ("triangulation", "fill_large_gaps_with"): "nan",
    ("triangulation", "remove_incomplete_frames"): False,
    ("triangulation", "sections_to_keep"): "all",
    ("triangulation", "show_interp_indices"): False,
    ("triangulation", "make_c3d"): False,
    ("triangulation", "min_chunk_size"): 1,
    ("triangulation", "handle_LR_swap"): False,
}


def main(project: Path) -> None:
    config = toml.load(project / "Config.toml")
    for (section, key), value in OVERRIDES.items():
        config.setdefault(section, {})[key] = value
    config["project"]["project_dir"] = str(project)
    print(json.dumps({f"{s}.{k}": v for (s, k), v in OVERRIDES.items()}))
    Pose2Sim.calibration(config)
    Pose2Sim.triangulation(config)


if __name__ == "__main__":
    main(Path(sys.argv[1]).resolve())
