"""benchmarks/pipeline_scale.py's core on tiny clips (plumbing only: synthesize, annotate in a fresh
instance, collect per-asset figures, fit exponents, write the doc and plots). The sweep itself is a
benchmark (minutes to hours)."""

import dataclasses
import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))

import pipeline_scale as ps  # noqa: E402


def test_exponent_of_a_power_law():
    xs = [60, 150, 300, 600]
    assert math.isclose(ps.exponent(xs, [2.0 * x ** 1.5 for x in xs]), 1.5, rel_tol=1e-9)
    assert math.isnan(ps.exponent([60], [1.0])) and math.isnan(ps.exponent([60, 150], [1.0, None]))


def test_measure_two_tiny_points_and_write_the_doc(tmp_path):
    points = [dataclasses.replace(ps.QUICK_BASE, frames=t, size="tiny") for t in (3, 6)]
    results = {p.name: ps.measure(p, tmp_path, only=("clip_manifest",)) for p in points}
    for p in points:
        r = results[p.name]
        assert r["failed"] == [] and r["synth_s"] > 0  # synthesized here, not found cached
        row = r["assets"]["clip_manifest"]
        assert row["status"] == "done" and row["wall_s"] > 0 and row["cpu_s"] > 0 and row["peak_rss_mb"] > 10
    docs = tmp_path / "docs" / "performance.md"
    docs.parent.mkdir()
    docs.write_text("# Performance\n\nhand-written intro\n")
    text = ps.report(results, {"frames": points}, docs, "benchmarks/pipeline_scale.py --test")
    assert "| clip_manifest |" in text and "b (CPU)" in text
    written = docs.read_text()
    assert written.startswith("# Performance\n\nhand-written intro") and ps.BEGIN in written
    assert (docs.parent / "performance" / "cpu_vs_frames.png").stat().st_size > 1000
    ps.report(results, {"frames": points}, docs, "again")  # the generated part is replaced, not appended
    assert docs.read_text().count(ps.BEGIN) == 1 and "again" in docs.read_text()
    again = ps.ensure_clip(points[0], tmp_path / "clips")
    assert again[1] == 0.0  # cached


def _row(asset, wall, cpu, peak):
    return {"asset": asset, "status": "done", "wall_s": wall, "cpu_s": cpu, "peak_rss_mb": peak}


def test_the_goal_verdict_reads_wall_memory_and_failures():
    ok = {"wall_s": 540.0, "cpu_s": 700.0, "failed": [], "assets": {"a": _row("a", 500, 650, 3000)}}
    assert "**met**" in ps.goal_verdict(ok) and "9.0 min wall" in ps.goal_verdict(ok)
    assert "**not met**" in ps.goal_verdict({**ok, "wall_s": 601.0})
    assert "**not met**" in ps.goal_verdict({**ok, "assets": {"a": _row("a", 500, 650, 9000)}})  # 8.8 GB
    assert "**not met**" in ps.goal_verdict({**ok, "failed": ["meshes: boom"]})
    assert "not measured" in ps.goal_verdict(None)


def test_the_shipped_estimator_table_gives_a_cost_per_image():
    full = ps.AXES["full"][0]
    results = {full.name: {"shipped": {"boxes_2d": {**_row("boxes_2d", 30.0, 40.0, 1500), "images": 80}}}}
    text = ps.shipped_table(results)
    assert f"| {full.name} | boxes_2d | 80 | 40 |" in text and "| 500 |" in text  # 40 s / 80 images
    assert ps.shipped_table({}) == ""
