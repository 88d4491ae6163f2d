# Dagster instance configuration for a *shared* Postgres server (dagster-postgres): runs, event
# logs and schedule/sensor state in one database, so several machines (CI runners, a team's
# web server, daemons) share one history. Products still go to $EH_STORAGE_ROOT.
#
# Use: point $DAGSTER_HOME/dagster.yaml at this file (symlink or copy) and set
#   EH_PG_HOST, EH_PG_PORT, EH_PG_DB, EH_PG_USER, EH_PG_PASSWORD
# (credentials stay in the environment, never in the file). docs/operations.md has the steps,
# tests/test_postgres.py runs it against a throwaway local server.

storage:
  postgres:
    postgres_db:
      hostname: {env: EH_PG_HOST}
      port: {env: EH_PG_PORT}
      db_name: {env: EH_PG_DB}
      username: {env: EH_PG_USER}
      password: {env: EH_PG_PASSWORD}
      # psycopg2 (installed with dagster-postgres): SQLAlchemy 2.1's plain postgresql:// means
      # psycopg 3, which dagster-postgres does not install.
      scheme: postgresql+psycopg2

# Compute logs: a folder every run worker, step process and Dask worker can write and the web
# server can read (a shared path), apart from the products; set EH_COMPUTE_LOG_DIR.
compute_logs:
  module: eh_assets.compute_logs
  class: ProjectComputeLogManager
  config:
    base_dir: {env: EH_COMPUTE_LOG_DIR}

# The same queue and pools as dagster.yaml (see the comments there).
concurrency:
  runs:
    max_concurrent_runs: 2
  pools:
    default_limit: 1

telemetry:
  enabled: false
