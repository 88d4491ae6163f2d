"""The parts of ``benchmarks/camera_poses.py --clips N`` that need no clip: the drawn specs and
the distribution table (the end-to-end run is a benchmark, minutes per clip)."""

import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))

from generalization import distribution, draw_specs, per_clip_markdown  # noqa: E402


def test_specs_cover_the_scenes_and_ranges_and_are_stable():
    specs = draw_specs(12, 60, "sample")
    assert specs == draw_specs(12, 60, "sample") and specs[:3] == draw_specs(3, 60, "sample")
    assert {s.scene for s in specs} == {"tagging", "fencing", "volleyball"}
    assert all(4 <= s.exo <= 15 and 2 <= s.people <= 4 and s.seed >= 1000 for s in specs)
    assert len({s.name for s in specs}) == len(specs)


def test_distribution_takes_the_worst_on_each_keys_bad_side():
    results = {"a": {"box_id_accuracy": 0.995, "mesh_mpjpe_m": 0.02, "mpjpe_m": 0.04},
               "b": {"box_id_accuracy": 0.985, "mesh_mpjpe_m": 0.028, "mpjpe_m": math.nan}}
    rows = {r["key"]: r for r in distribution(results)}
    assert rows["box_id_accuracy"]["worst"] == 0.985 and rows["box_id_accuracy"]["holds"] == "NO"
    assert rows["mesh_mpjpe_m"]["worst"] == 0.028 and rows["mesh_mpjpe_m"]["holds"] == "yes"
    assert rows["mpjpe_m"]["n"] == 1 and rows["mpjpe_m"]["of"] == 2 and rows["mpjpe_m"]["bar"] == ""
    assert rows["box_id_accuracy"]["median"] == 0.99


def test_per_clip_table_marks_the_clip_that_misses_a_bar():
    results = {"a": {"box_id_accuracy": 0.995, "mesh_mpjpe_m": 0.02, "mpjpe_m": 0.04},
               "b": {"box_id_accuracy": 0.985, "mesh_mpjpe_m": math.nan}}
    lines = per_clip_markdown(results).splitlines()
    assert lines[0] == "| clip | box_id_accuracy | mesh_mpjpe_m |"  # barred keys only, in BARS order
    assert lines[2] == "| a | 0.995 | 0.02 |"
    assert lines[3] == "| b | **0.985** | - |"
