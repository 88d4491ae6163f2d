# Dagster instance configuration of the EgoHumans project.
# `eh annotate` and `eh ui` use DAGSTER_HOME (default <repo>/.dagster) and symlink
# $DAGSTER_HOME/dagster.yaml to this file; a plain `dagster dev` from the repo root without
# DAGSTER_HOME reads this file too (for its temporary instance in ./.tmp_dagster_home_*).

# Storage: SQLite in the instance folder (runs in history/runs.db, event logs in history/runs/,
# schedules/sensors in schedules/). That is Dagster's default for a local instance, so it is not
# spelled out: `storage: sqlite: base_dir: {env: DAGSTER_HOME}` would fail for the temporary
# instance of a plain `dagster dev` (DAGSTER_HOME unset), and a fixed path would ignore
# DAGSTER_HOME. tests/test_definitions.py checks the storage really is SQLite under the folder.

concurrency:
  # The run queue (QueuedRunCoordinator, Dagster's default): runs beyond this wait in the queue.
  # Two: the pipeline's stages are CPU-bound and a laptop has few cores.
  runs:
    max_concurrent_runs: 2
  # Pools: an asset with `pool="gpu"` (training, later) takes a slot. dagster.yaml in Dagster OSS
  # has no per-pool limits, only this default for every pool without one: the `gpu` pool gets 1.
  # `eh annotate`/`eh ui` also set `gpu` to 1 explicitly (shown in the UI's Concurrency page).
  pools:
    default_limit: 1

# Compute logs (each step's stdout/stderr) in <instance>/compute_logs, not in Dagster's default
# <instance>/storage, which is also the default storage root of the products (.dagster/storage):
# eh_assets/compute_logs.py. A cluster sets base_dir to a folder every process reads (docs/scaling.md).
compute_logs:
  module: eh_assets.compute_logs
  class: ProjectComputeLogManager

telemetry:
  enabled: false

# Run monitoring (the daemon of `eh ui` / `dagster dev`): a run stuck launching is failed after
# start_timeout_seconds, one stuck canceling after cancel_timeout_seconds, and any run still
# going after max_runtime_seconds (24 h; a run may set the `dagster/max_runtime_seconds` tag) is
# terminated and failed — the only way Dagster's DefaultRunLauncher, which cannot see whether a
# run worker is alive, ends a run whose worker was killed. On the machine that ran it, such a run
# is marked failed at once by eh_assets.run_health (at `eh annotate` / `eh ui` start and every
# reannotate_stale_clips tick). docs/operations.md, "Failure modes".
run_monitoring:
  enabled: true
  start_timeout_seconds: 300
  cancel_timeout_seconds: 300
  max_runtime_seconds: 86400
  poll_interval_seconds: 120
