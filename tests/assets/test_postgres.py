"""The Postgres instance variant (dagster-postgres.yaml): a throwaway local PostgreSQL server on
loopback, both clips materialized *in parallel* with the multiprocess executor against it, every
partition materialized and no lock / serialization errors.

Skipped, with the reason, where the PostgreSQL server binaries (Debian's ``postgresql`` package,
which .ci/run installs) or dagster-postgres are missing.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import dagster as dg
import pytest
from postgres_server import postgres  # noqa: F401 — the fixture

from eh_assets.defs.partitions import CLIPS as CLIPS_DEF

PROJECT_ROOT = Path(__file__).resolve().parents[2]
CLIPS = ("tagging_s01", "fencing_s02")  # the sample clips in data_samples/
RUN_TIMEOUT_S = 240
LOCK_ERRORS = ("deadlock", "could not serialize", "database is locked", "lock timeout", "LockNotAvailable")


def test_parallel_multiprocess_backfill_on_postgres(tmp_path, postgres, monkeypatch):
    home, data, storage = tmp_path / "home", tmp_path / "data", tmp_path / "storage"
    home.mkdir()
    shutil.copyfile(PROJECT_ROOT / "dagster-postgres.yaml", home / "dagster.yaml")
    data.mkdir()
    for clip in CLIPS:
        (data / clip).symlink_to(PROJECT_ROOT / "data_samples" / clip, target_is_directory=True)
    env = {**os.environ, **postgres.env(), "DAGSTER_HOME": str(home), "EH_DATA_ROOT": str(data),
           "EH_COMPUTE_LOG_DIR": str(tmp_path / "compute_logs"),
           "EH_STORAGE_ROOT": str(storage)}
    for name, value in env.items():
        monkeypatch.setenv(name, value)

    with dg.DagsterInstance.get() as instance:
        assert type(instance.run_storage).__name__ == "PostgresRunStorage"
        assert type(instance.event_log_storage).__name__ == "PostgresEventLogStorage"
        instance.add_dynamic_partitions(CLIPS_DEF, list(CLIPS))

    # Both clips at once, each run with the multiprocess executor (the default of an asset job
    # run from the CLI): two run processes and their step processes write to one database.
    logs = {clip: tmp_path / f"{clip}.log" for clip in CLIPS}
    procs = {}
    for clip in CLIPS:
        with logs[clip].open("w") as out:
            procs[clip] = subprocess.Popen(
                [sys.executable, "-m", "dagster", "asset", "materialize", "-m", "eh_assets.definitions",
                 "--select", "clip_manifest", "--partition", clip],
                cwd=PROJECT_ROOT, env=env, stdout=out, stderr=subprocess.STDOUT,
            )
    deadline = time.monotonic() + RUN_TIMEOUT_S
    for clip, proc in procs.items():
        try:
            proc.wait(timeout=max(1.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            proc.kill()
            pytest.fail(f"{clip}: not done after {RUN_TIMEOUT_S} s:\n{logs[clip].read_text()[-3000:]}")
        assert proc.returncode == 0, logs[clip].read_text()[-3000:]
    text = "\n".join(log.read_text() for log in logs.values())
    assert not [e for e in LOCK_ERRORS if e.lower() in text.lower()], text[-3000:]

    with dg.DagsterInstance.get() as instance:
        runs = instance.get_run_records()
        assert len(runs) == 2 and {r.dagster_run.status for r in runs} == {dg.DagsterRunStatus.SUCCESS}
        assert {r.dagster_run.tags["dagster/partition"] for r in runs} == set(CLIPS)
        started = [r.start_time for r in runs]
        ended = [r.end_time for r in runs]
        assert max(started) < min(ended), "the two runs did not overlap: nothing ran in parallel"
        for record in runs:
            events = instance.all_logs(record.dagster_run.run_id)
            assert any(e.dagster_event and e.dagster_event.event_type_value == "STEP_WORKER_STARTED"
                       for e in events), "not the multiprocess executor (no step worker process)"
        materialized = instance.fetch_materializations(dg.AssetKey("clip_manifest"), limit=10).records
        assert sorted(r.partition_key for r in materialized) == sorted(CLIPS)
    for clip in CLIPS:
        assert (storage / "clip_manifest" / f"{clip}.parquet").is_file()
