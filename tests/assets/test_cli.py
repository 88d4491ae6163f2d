"""The `eh` command: installed console script, `eh annotate` end to end on a persistent instance."""

from __future__ import annotations

import importlib.metadata
import re
import subprocess
import sys
from pathlib import Path

import dagster as dg
import pytest
from capture_factory import write_capture
from typer.testing import CliRunner

from eh_assets.cli import app
from eh_assets.defs.partitions import CLIPS

runner = CliRunner()


@pytest.fixture
def env(tmp_path, monkeypatch):
    """A private DAGSTER_HOME and storage root; the data root holds two good clips."""
    monkeypatch.setenv("DAGSTER_HOME", str(tmp_path / "home"))
    monkeypatch.setenv("EH_STORAGE_ROOT", str(tmp_path / "storage"))
    monkeypatch.delenv("EH_DATA_ROOT", raising=False)
    data = tmp_path / "data"
    write_capture(data / "tagging" / "clip_a", frames=2, with_mps=False, with_colmap=False)
    write_capture(data / "tagging" / "clip_b", frames=3, exo_cameras=3, with_mps=False, with_colmap=False)
    return tmp_path


def test_eh_is_an_installed_console_command():
    (entry,) = importlib.metadata.entry_points(group="console_scripts", name="eh")
    assert entry.load() is app, "run `make test` (it installs the project) or `pip install -e .`"
    proc = subprocess.run([sys.executable, "-m", "eh_assets.cli", "--help"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0
    for command in ("annotate", "ui", "synth", "backfill", "eval", "track"):
        assert command in proc.stdout


def test_annotate_registers_materializes_and_summarizes(env):
    # The factory's captures carry no detector output, so this drives the CLI over clip_manifest alone.
    result = runner.invoke(app, ["annotate", str(env / "data"), "--asset", "clip_manifest"])
    assert result.exit_code == 0, result.output
    lines = result.output.splitlines()
    rows = [line.split() for line in lines if line.startswith("clip_manifest ")]
    assert [(r[1], r[2]) for r in rows] == [("tagging-clip_a", "materialized"), ("tagging-clip_b", "materialized")]
    assert "frames=2" in next(x for x in lines if x.startswith("clip_manifest ") and "tagging-clip_a" in x)
    assert "views=6" in result.output  # clip_b: 3 exo + 1 Aria x 3 streams
    assert "4/4 succeeded over 2 clip(s)" in result.output  # 2 x (clip_manifest + its images_valid check)
    # a line as each asset x clip starts and ends, with its elapsed time (eh_assets.progress)
    assert re.search(r"clip_manifest \[tagging-clip_a\] started\n", result.output)
    assert re.search(r"clip_manifest \[tagging-clip_b\] done in \d+\.\d s \(CPU \d+\.\d s, peak RSS \d+ MB\)", result.output)
    assert (env / "storage" / "clip_manifest" / "tagging-clip_b.parquet").is_file()
    assert (env / "home" / "dagster.yaml").is_symlink()
    with dg.DagsterInstance.from_config(str(env / "home")) as instance:  # persistent: readable afterwards
        assert sorted(instance.get_dynamic_partitions(CLIPS)) == ["tagging-clip_a", "tagging-clip_b"]
        done = instance.get_materialized_partitions(dg.AssetKey("clip_manifest"))
        assert done == {"tagging-clip_a", "tagging-clip_b"}
    assert "camera_poses" not in result.output  # downstream of clip_manifest: not selected
    again = runner.invoke(app, ["annotate", str(env / "data"), "--clip", "clip_b", "-a", "clip_manifest"])  # folder name works too
    assert again.exit_code == 0, again.output
    assert [line.split()[1] for line in again.output.splitlines() if line.startswith("clip_manifest ")] == ["tagging-clip_b"]


def test_annotate_failure_is_reported_without_a_traceback(env):
    bad = env / "data" / "tagging" / "clip_b" / "ego" / "aria01" / "calib" / "00002.txt"
    bad.write_text("header\n1 2 3\n")
    result = runner.invoke(app, ["annotate", str(env / "data"), "--asset", "clip_manifest"])
    assert result.exit_code == 1, result.output
    assert "Traceback" not in result.output
    statuses = {line.split()[1]: line.split()[2] for line in result.output.splitlines() if line.startswith("clip_manifest ")}
    assert statuses == {"tagging-clip_a": "materialized", "tagging-clip_b": "failed"}
    assert f"error: clip_manifest [tagging-clip_b]: CaptureFormatError: {bad}" in result.output
    assert "2/4 succeeded" in result.output  # clip_a: asset + check; clip_b: both failed


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["annotate", "{tmp}/nowhere"], "{tmp}/nowhere: data root not found"),
        (["annotate", "{tmp}/data", "--clip", "no_such_clip"], "no clip (or several) for ['no_such_clip'] here"),
        (["annotate", "{tmp}/data", "--asset", "no_such_asset"], "unknown asset(s) ['no_such_asset']"),
        (["annotate", "{tmp}/data", "--executor", "ray"], "unknown executor 'ray'"),
        (["annotate", "{tmp}/data", "--scheduler", "tcp://127.0.0.1:1"], "is for --executor dask, not in_process"),
    ],
)
def test_annotate_bad_input_exits_2_with_a_clear_message(env, args, message):
    result = runner.invoke(app, [a.format(tmp=env) for a in args])
    assert result.exit_code == 2, result.output
    assert message.format(tmp=env) in result.output and "Traceback" not in result.output
    assert not (env / "home").exists()  # nothing touched before the input was checked


def test_annotate_with_the_multiprocess_executor_runs_the_code_locations_job(env):
    """--executor other than in_process: the code location's own asset job through execute_job,
    its steps in child processes, data and storage roots from the command (run config)."""
    storage = env / "other_storage"
    result = runner.invoke(app, ["annotate", str(env / "data"), "--asset", "clip_manifest", "--executor",
                                 "multiprocess", "--storage-root", str(storage)])
    assert result.exit_code == 0, result.output
    assert "4/4 succeeded over 2 clip(s)" in result.output
    assert (storage / "clip_manifest" / "tagging-clip_a.parquet").is_file()
    assert not (env / "storage").exists()  # $EH_STORAGE_ROOT of this process: not used by the steps
    with dg.DagsterInstance.from_config(str(env / "home")) as instance:
        (record, *_) = instance.get_run_records()
        assert record.dagster_run.run_config["execution"] == {"config": {"multiprocess": {}}}
        events = instance.all_logs(record.dagster_run.run_id)
        assert any(e.dagster_event and e.dagster_event.event_type_value == "STEP_WORKER_STARTED" for e in events)


def test_synth_help_lists_its_options():
    result = runner.invoke(app, ["synth", "--help"])
    assert result.exit_code == 0
    for option in ("--scene", "--seed", "--frames", "--people", "--exo", "--size"):
        assert option in result.output


def test_synth_passes_its_options_to_the_simulator(tmp_path):
    # The simulator validates before it renders: a bad option comes back as a clear exit 2.
    result = runner.invoke(app, ["synth", str(tmp_path / "c"), "--scene", "tagging", "--seed", "1", "--people", "9"])
    assert result.exit_code == 2, result.output
    assert "error: people must be 2-4" in result.output and "Traceback" not in result.output
    assert not (tmp_path / "c").exists()


def test_a_warn_check_is_reported_but_does_not_fail_the_run():
    from eh_assets.cli.annotate_runner import Outcome, format_summary

    outcomes = [
        Outcome("boxes_2d", "c", "materialized", {"boxes": 10}),
        Outcome("boxes_2d:detector_coverage", "c", "warned", {"coverage": 0.4}, "check failed (WARN)"),
        Outcome("boxes_2d:gt_mean_iou", "c", "failed", {}, "check failed (ERROR)"),
    ]
    assert [o.ok for o in outcomes] == [True, True, False]
    text = format_summary(outcomes)
    assert "warning: boxes_2d:detector_coverage [c]: check failed (WARN)" in text
    assert "error: boxes_2d:gt_mean_iou [c]: check failed (ERROR)" in text
    assert "coverage=0.4" in text and "2/3 succeeded" in text


def test_every_check_shows_its_figure_and_bar_passed_or_failed():
    from eh_assets.cli.annotate_runner import Outcome, format_summary

    detail = "box_id_accuracy=0.9774 (>= 0.99 FAILS)"
    outcomes = [
        Outcome("cylinders:plausible_heights", "c", "passed", {}, "", "height_m_max=2.581 (<= 3.399)"),
        Outcome("boxes_2d:gt_id_accuracy", "c", "warned", {}, f"check failed (WARN): {detail}", detail),
        Outcome("camera_poses:exo_registered", "c", "failed", {}, "check failed (ERROR): exo_missing=1 (<= 0 FAILS)",
                "exo_missing=1 (<= 0 FAILS)"),
    ]
    text = format_summary(outcomes)
    row = next(line for line in text.splitlines() if line.startswith("cylinders:plausible_heights"))
    assert row.endswith("height_m_max=2.581 (<= 3.399)")
    assert f"warning: boxes_2d:gt_id_accuracy [c]: check failed (WARN): {detail}" in text
    assert "error: camera_poses:exo_registered [c]: check failed (ERROR): exo_missing=1 (<= 0 FAILS)" in text
    assert "see error below" not in text

