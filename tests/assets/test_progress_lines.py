"""eh_assets.progress: start / end lines of an asset x clip, its stages' progress as Dagster log
events, and the binding of eh_core.progress to tqdm + context.log."""

import logging

import dagster as dg

from eh_assets.progress import DagsterProgress, print_progress_lines, timed
from eh_core.progress import track

PARTS = dg.StaticPartitionsDefinition(["clip_a"])


@dg.asset(partitions_def=PARTS)
@timed
def staged(context: dg.AssetExecutionContext) -> int:
    return sum(track(range(4), "fitting (persons)"))


@dg.asset(partitions_def=PARTS)
@timed
def broken(context: dg.AssetExecutionContext):
    yield dg.Output(1)
    raise ValueError("bad input")


class FakeLog:
    def __init__(self):
        self.lines = []

    def info(self, message):
        self.lines.append(message)


def test_reporter_logs_counts_and_eta_in_tqdm_format():
    log = FakeLog()
    progress = DagsterProgress(log, "meshes [c]", interval_s=3600.0)
    for done in range(0, 11):
        progress.update("mesh fitting", done, 10)
    progress.close("mesh fitting")
    assert len(log.lines) == 2  # the first update, then the one that reached the total (throttled between)
    assert log.lines[0].startswith("meshes [c] mesh fitting:") and "0/10" in log.lines[0]
    assert "10/10" in log.lines[1] and "<" in log.lines[1]  # tqdm's [elapsed<remaining] field


def test_asset_lines_in_terminal_and_dagster_log(capsys, caplog):
    caplog.set_level(logging.INFO, logger="eh_assets.progress")
    with dg.instance_for_test() as instance, print_progress_lines():
        result = dg.materialize([staged], instance=instance, partition_key="clip_a")
        assert result.output_for_node("staged") == 6
        messages = [e.user_message for e in instance.all_logs(result.run_id)]
    out = capsys.readouterr().out
    assert "staged [clip_a] started" in out and "staged [clip_a] done in" in out
    end = [r for r in caplog.records if getattr(r, "status", "") == "done"]
    assert len(end) == 1 and end[0].asset == "staged" and end[0].clip == "clip_a"
    assert end[0].wall_s >= 0 and end[0].cpu_s >= 0 and end[0].peak_rss_mb > 0
    assert any("fitting (persons)" in m and "4/4" in m for m in messages)  # the UI's run view
    assert any("staged [clip_a] done in" in m for m in messages)


def test_failed_asset_says_failed(caplog):
    caplog.set_level(logging.INFO, logger="eh_assets.progress")
    with dg.instance_for_test() as instance:
        result = dg.materialize([broken], instance=instance, partition_key="clip_a", raise_on_error=False)
    assert not result.success
    assert [r.status for r in caplog.records if r.name == "eh_assets.progress"] == ["started", "failed"]
