"""The code location loads and validates; the project's dagster.yaml configures the instance."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import dagster as dg
import pytest

from eh_assets.defs.assets._clip_asset import ANNOTATION_GROUP, PRODUCT_IO_MANAGER_KEY
from eh_assets.definitions import defs
from eh_assets.cli.instance import GPU_POOL, ensure_pools, prepare_dagster_home
from eh_assets.defs.partitions import clips_partitions

PROJECT_ROOT = Path(__file__).resolve().parents[2]


def test_definitions_load_and_validate():
    dg.Definitions.validate_loadable(defs)
    keys = {spec.key for spec in defs.resolve_all_asset_specs()}
    assert dg.AssetKey("clip_manifest") in keys
    assert {"data_root", PRODUCT_IO_MANAGER_KEY} <= set(defs.resources)
    assert defs.resolve_sensor_def("clip_folder_sensor") is not None
    assert defs.resolve_job_def("annotate_clip") is not None


def test_every_annotation_asset_follows_the_clip_asset_pattern():
    graph = defs.resolve_asset_graph()
    annotation = [n for n in graph.asset_nodes if n.group_name == ANNOTATION_GROUP]
    assert annotation, "no annotation assets"
    for node in annotation:
        name = node.key.to_user_string()
        assert node.partitions_def == clips_partitions, name
        assert node.code_version, f"{name}: code_version missing"
        assert node.owners and node.description, name
        assert {"python", "parquet"} <= set(node.kinds), name
        assets_def = graph.assets_def_for_key(node.key)
        assert assets_def.get_io_manager_key_for_asset_key(node.key) == PRODUCT_IO_MANAGER_KEY, name


def test_dagster_cli_finds_the_definitions_from_the_repo_root_with_no_flags():
    env = {k: v for k, v in os.environ.items() if k != "DAGSTER_HOME"}  # the plain `dagster dev` case
    proc = subprocess.run(
        [sys.executable, "-m", "dagster", "definitions", "validate"],
        cwd=PROJECT_ROOT, env=env, capture_output=True, text=True, timeout=120,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "Validation successful for code location egohumans" in proc.stderr + proc.stdout


@pytest.mark.skipif(shutil.which("dg") is None, reason="dg (dagster-dg-cli) is not installed")
def test_dg_finds_the_definitions():
    proc = subprocess.run(["dg", "check", "defs"], cwd=PROJECT_ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]


def test_instance_uses_the_project_dagster_yaml(tmp_path, monkeypatch):
    monkeypatch.setenv("DAGSTER_HOME", str(tmp_path / "unused"))  # restored after the test
    home = prepare_dagster_home(tmp_path / "home")
    assert os.environ["DAGSTER_HOME"] == str(home)
    link = home / "dagster.yaml"
    assert link.is_symlink() and link.resolve() == (PROJECT_ROOT / "dagster.yaml").resolve()
    prepare_dagster_home(home)  # idempotent
    assert link.is_symlink()
    with dg.DagsterInstance.get() as instance:
        assert type(instance.run_storage).__name__ == "SqliteRunStorage"
        assert (home / "history" / "runs.db").is_file()
        config = instance.get_concurrency_config()
        assert config.run_queue_config is not None and config.run_queue_config.max_concurrent_runs == 2
        assert config.pool_config.default_pool_limit == 1
        assert type(instance.run_coordinator).__name__ == "QueuedRunCoordinator"
        ensure_pools(instance)
        assert instance.event_log_storage.get_concurrency_info(GPU_POOL).slot_count == 1
        instance.event_log_storage.set_concurrency_slots(GPU_POOL, 3)  # a user's own choice ...
        ensure_pools(instance)
        assert instance.event_log_storage.get_concurrency_info(GPU_POOL).slot_count == 3  # ... is kept


def test_an_instance_with_its_own_config_is_left_alone(tmp_path, monkeypatch):
    monkeypatch.setenv("DAGSTER_HOME", str(tmp_path))
    own = tmp_path / "dagster.yaml"
    own.write_text("telemetry:\n  enabled: false\n")
    with pytest.warns(UserWarning, match="keeping the instance's own config"):
        prepare_dagster_home()
    assert not own.is_symlink() and own.read_text() == "telemetry:\n  enabled: false\n"


def test_compute_logs_live_apart_from_the_products(tmp_path, monkeypatch):
    from eh_assets.defs.resources import DEFAULT_STORAGE_ROOT

    monkeypatch.delenv("EH_STORAGE_ROOT", raising=False)
    home = prepare_dagster_home(tmp_path / "home")
    with dg.DagsterInstance.get() as instance:
        manager = instance.compute_log_manager
        assert type(manager).__name__ == "ProjectComputeLogManager"
        assert Path(manager._base_dir) == home / "compute_logs"
    # the products' default root is <project>/.dagster/storage: no longer Dagster's compute-log folder
    assert Path(manager._base_dir).name != Path(DEFAULT_STORAGE_ROOT).name


@pytest.mark.parametrize("executor, config", [
    ("in_process", {"in_process": {}}),
    ("multiprocess", {"multiprocess": {}}),
    ("dask", {"dask": {"cluster": {"existing": {"address": "tcp://127.0.0.1:8786"}}}}),
])
def test_every_job_takes_the_executor_setting_in_its_run_config(executor, config):
    from eh_assets.defs.executors import execution_config

    run_config = execution_config(executor, "tcp://127.0.0.1:8786" if executor == "dask" else None)
    assert run_config == {"execution": {"config": config}}
    for job in (defs.resolve_job_def("annotate_clip"), defs.resolve_implicit_global_asset_job_def()):
        assert job.executor_def.name == "eh_executor"
        schema = job.run_config_schema.config_type
        result = dg._config.validate.validate_config(schema, run_config)  # noqa: SLF001 — Dagster's own validator
        assert result.success, [e.message for e in result.errors]


def test_the_executor_setting_refuses_what_it_cannot_do():
    from eh_assets.defs.executors import execution_config

    with pytest.raises(ValueError, match="unknown executor 'ray'"):
        execution_config("ray")
    with pytest.raises(ValueError, match="--scheduler tcp://h:1 is for --executor dask"):
        execution_config("multiprocess", "tcp://h:1")
    assert execution_config("dask") == {"execution": {"config": {"dask": {"cluster": {"local": {}}}}}}


def test_gpu_pool_asset_asks_dask_for_a_gpu_worker_and_heavy_assets_retry():
    graph = defs.resolve_asset_graph()
    model = graph.assets_def_for_key(dg.AssetKey("egoformer_model"))
    assert model.op.tags["dagster-dask/resource_requirements"] == '{"GPU": 1}'
    assert model.op.pool == "gpu"
    for name in ("camera_poses", "boxes_2d", "poses_2d", "meshes", "egoformer_model"):
        policy = graph.assets_def_for_key(dg.AssetKey(name)).op.retry_policy
        assert policy is not None and policy.max_retries >= 1, name
