"""``eh annotate --executor dask`` on a real Dask cluster on this machine: a ``dask scheduler`` and
two ``dask worker`` processes on loopback (separate OS processes, no nanny, so a killed worker
stays dead), the Dagster instance on a throwaway Postgres server (tests/postgres_server.py).

What runs: ``boxes_2d`` and ``poses_2d`` (detection, then 2D pose: the per-view stages) of both
sample clips, with their checks. The products upstream of them (clip_manifest, camera_poses from
the clips' ground-truth calibration, cylinders) are written once by eh_core and given to every
run with ``--reuse``: the SfM of ``camera_poses`` takes minutes per clip on a shared 2-core
machine and is not what these tests are about.

Checked: every partition materialized; the products equal an in-process run's (Parquet tables,
exactly); each step ran on a worker of the cluster (the scheduler's task stream, not our logs);
one worker killed while it runs a step, and the run still succeeds (Dask re-runs the lost task on
the other worker). Then the same against an S3 API on loopback (moto's standalone server, a
stand-in for S3), with the storage root ``s3://...``.
"""

from __future__ import annotations

import dataclasses
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import dagster as dg
import numpy as np
import pytest
from dagster_server import free_port
from postgres_server import postgres_module  # noqa: F401 — the fixture

from eh_assets.defs.io_manager import product_path, read_product, write_product
from eh_core.camera_poses import camera_poses_from_ground_truth
from eh_core.capture.layout import read_manifest
from eh_core.cylinders import CylinderSettings, compute_cylinders

distributed = pytest.importorskip("distributed", reason="dask distributed is not installed")

PROJECT_ROOT = Path(__file__).resolve().parents[2]
CLIPS = ("tagging_s01", "fencing_s02")
UPSTREAM = ("clip_manifest", "camera_poses", "cylinders")
RUN = ("boxes_2d", "poses_2d")  # the assets the runs compute (--asset poses_2d, upstream reused)
BIN = Path(sys.executable).parent
RUN_TIMEOUT_S = 900  # two clips, each worker loading the code location once, on 2 shared cores
BUCKET = "eh-products"


def _write_upstream(root: Path) -> None:
    for clip in CLIPS:
        folder = PROJECT_ROOT / "data_samples" / clip
        manifest = read_manifest(folder)
        poses = camera_poses_from_ground_truth(folder)
        cylinders = compute_cylinders(poses, {str(k): int(v) for k, v in manifest.wearers.items()}, CylinderSettings())
        for name, product in zip(UPSTREAM, (manifest, poses, cylinders)):
            write_product(product, product_path(root, dg.AssetKey(name), clip),
                          {b"eh.asset_key": name.encode(), b"eh.partition": clip.encode()})


class Cluster:
    """``dask scheduler`` + two ``dask worker`` processes, each its own OS process on 127.0.0.1."""

    def __init__(self, folder: Path, env: dict[str, str]) -> None:
        self.folder, self.env = folder, env
        self.address = f"tcp://127.0.0.1:{free_port()}"
        self.procs: dict[str, subprocess.Popen] = {}

    def _start(self, name: str, *args: str) -> None:
        log = (self.folder / f"{name}.log").open("w")
        self.procs[name] = subprocess.Popen([str(BIN / "dask"), *args], cwd=PROJECT_ROOT, env=self.env,
                                            stdout=log, stderr=subprocess.STDOUT)

    def start(self) -> None:
        port = self.address.rsplit(":", 1)[1]
        self._start("scheduler", "scheduler", "--host", "127.0.0.1", "--port", port, "--no-dashboard")
        for name in ("worker-a", "worker-b"):
            self._start(name, "worker", self.address, "--name", name, "--nthreads", "1", "--no-nanny",
                        "--no-dashboard", "--host", "127.0.0.1")
        with distributed.Client(self.address, timeout=120) as client:
            client.wait_for_workers(2, timeout=180)
            # The scheduler records its task stream from the first request for it on (it installs
            # its TaskStreamPlugin then; without a dashboard nothing else does).
            assert client.get_task_stream() == ()

    def kill(self, name: str) -> None:
        self.procs[name].send_signal(signal.SIGKILL)
        self.procs[name].wait(timeout=30)

    def stop(self) -> None:
        for proc in self.procs.values():
            if proc.poll() is None:
                proc.terminate()
        for proc in self.procs.values():
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()

    def log(self, name: str) -> str:
        return (self.folder / f"{name}.log").read_text()[-3000:]


@pytest.fixture(scope="module")
def setup(tmp_path_factory, postgres_module):
    tmp = tmp_path_factory.mktemp("dask")
    home = tmp / "home"
    home.mkdir()
    shutil.copyfile(PROJECT_ROOT / "dagster-postgres.yaml", home / "dagster.yaml")
    reuse = tmp / "upstream"
    _write_upstream(reuse)
    env = {**os.environ, **postgres_module.env(), "DAGSTER_HOME": str(home), "EH_PROJECT_ROOT": str(PROJECT_ROOT),
           "EH_COMPUTE_LOG_DIR": str(tmp / "compute_logs"),
           "PYTHONPATH": os.pathsep.join([str(PROJECT_ROOT), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep)}
    env.pop("EH_STORAGE_ROOT", None)
    reference = tmp / "in_process"
    proc = _annotate(env, reuse, str(reference), [])
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return {"tmp": tmp, "env": env, "reuse": reuse, "reference": reference}


def _annotate_args(reuse: Path, storage: str, extra: list[str]) -> list[str]:
    return [sys.executable, "-m", "eh_assets.cli", "annotate", str(PROJECT_ROOT / "data_samples"),
            "--asset", RUN[-1], "--reuse", str(reuse), "--storage-root", storage, *extra]


def _annotate(env, reuse, storage, extra) -> subprocess.CompletedProcess:
    return subprocess.run(_annotate_args(reuse, storage, extra), cwd=PROJECT_ROOT, env=env, capture_output=True,
                          text=True, timeout=RUN_TIMEOUT_S)


def _assert_same_products(root_a, root_b) -> None:
    """Every field of every product equal, arrays exactly (NaN = NaN: a missing observation)."""
    for clip in CLIPS:
        for name in RUN:
            a = read_product(product_path(root_a, dg.AssetKey(name), clip))
            b = read_product(product_path(root_b, dg.AssetKey(name), clip))
            assert type(a) is type(b) and a.num_rows > 0, f"{name} [{clip}]"
            for field in dataclasses.fields(a):
                x, y = getattr(a, field.name), getattr(b, field.name)
                if isinstance(x, np.ndarray):
                    np.testing.assert_array_equal(x, y, err_msg=f"{name} [{clip}].{field.name}")
                else:
                    assert x == y, f"{name} [{clip}].{field.name}: {x!r} != {y!r}"


def _dask_runs(instance: dg.DagsterInstance, storage: str) -> list[dg.DagsterRun]:
    runs = [r for r in instance.get_runs() if r.run_config.get("execution", {}).get("config", {}).get("dask")
            and r.run_config["resources"]["storage"]["config"]["root"] == storage]
    assert {r.tags["dagster/partition"] for r in runs} == set(CLIPS)
    assert all(r.status == dg.DagsterRunStatus.SUCCESS for r in runs), [(r.run_id, r.status) for r in runs]
    return runs


def _assert_steps_ran_on_workers(stream: list[dict], runs: list[dg.DagsterRun], workers: set[str]) -> None:
    """Every step of every run is a task the scheduler saw finish on one of ``workers``."""
    done = {t["key"]: t["worker"] for t in stream}
    for run in runs:
        for step in RUN:
            key = f"__ASSET_JOB.{run.run_id}.{step}"
            assert done.get(key) in workers, f"{key}: not in the scheduler's task stream as run on a worker"


def _assert_materialized(instance: dg.DagsterInstance, runs: list[dg.DagsterRun]) -> None:
    ids = {r.run_id for r in runs}
    for name in RUN:
        records = instance.fetch_materializations(dg.AssetKey(name), limit=100).records
        assert {r.partition_key for r in records if r.run_id in ids} == set(CLIPS), name


def test_annotate_on_a_dask_cluster_survives_a_killed_worker(setup, monkeypatch):
    tmp, env = setup["tmp"], setup["env"]
    cluster = Cluster(tmp, env)
    storage = str(tmp / "dask_products")
    try:
        cluster.start()
        with distributed.Client(cluster.address) as client:
            workers = {w["id"]: a for a, w in client.scheduler_info()["workers"].items()}
            t0 = time.time()
            with (tmp / "annotate.log").open("w") as out:
                run = subprocess.Popen(_annotate_args(setup["reuse"], storage, [
                    "--executor", "dask", "--scheduler", cluster.address]),
                    cwd=PROJECT_ROOT, env=env, stdout=out, stderr=subprocess.STDOUT)
            victim, victim_task = None, None
            deadline = time.monotonic() + RUN_TIMEOUT_S
            while victim is None and run.poll() is None and time.monotonic() < deadline:
                for address, tasks in client.processing().items():  # the scheduler's view: task keys per worker
                    steps = [k for k in tasks if str(k).endswith(".boxes_2d")]
                    if steps:
                        victim = next(n for n, a in workers.items() if a == address)
                        victim_task = steps[0]
                        time.sleep(3)  # well inside the step: its worker has started it
                        cluster.kill(victim)
                        break
                time.sleep(0.2)
            assert victim is not None, "no boxes_2d task was seen running on a worker"
            run.wait(timeout=max(1.0, deadline - time.monotonic()))
            text = (tmp / "annotate.log").read_text()
            assert run.returncode == 0, text[-4000:] + cluster.log("scheduler")
            assert "12/12 succeeded over 2 clip(s)" in text, text[-3000:]  # 2 clips x (2 assets + 4 checks)
            stream = client.get_task_stream(start=t0)
            survivor = {a for n, a in workers.items() if n != victim}
            # the killed worker's step finished on the other one (Dask re-ran the lost task)
            assert {t["worker"] for t in stream if t["key"] == victim_task} == survivor, stream
        monkeypatch.setenv("DAGSTER_HOME", env["DAGSTER_HOME"])
        for name in ("EH_PG_HOST", "EH_PG_PORT", "EH_PG_DB", "EH_PG_USER", "EH_PG_PASSWORD", "EH_COMPUTE_LOG_DIR"):
            monkeypatch.setenv(name, env[name])
        with dg.DagsterInstance.get() as instance:
            runs = _dask_runs(instance, storage)
            _assert_materialized(instance, runs)
        _assert_steps_ran_on_workers(stream, runs, set(workers.values()))
        _assert_same_products(setup["reference"], Path(storage))
    finally:
        cluster.stop()


@pytest.fixture
def s3_server(setup):
    """moto's standalone server (a stand-in for S3) on loopback, with one empty bucket."""
    pytest.importorskip("moto", reason="moto[server] is not installed")
    s3fs = pytest.importorskip("s3fs", reason="s3fs is not installed")
    port = free_port()
    log = (setup["tmp"] / "moto.log").open("w")
    proc = subprocess.Popen([sys.executable, "-m", "moto.server", "-H", "127.0.0.1", "-p", str(port)],
                            stdout=log, stderr=subprocess.STDOUT)
    env = {"AWS_ACCESS_KEY_ID": "testing", "AWS_SECRET_ACCESS_KEY": "testing", "AWS_DEFAULT_REGION": "us-east-1",
           "AWS_ENDPOINT_URL": f"http://127.0.0.1:{port}", "FSSPEC_S3_ENDPOINT_URL": f"http://127.0.0.1:{port}"}
    try:
        deadline = time.monotonic() + 60
        while True:
            try:
                fs = s3fs.S3FileSystem(key="testing", secret="testing", endpoint_url=env["AWS_ENDPOINT_URL"])
                fs.mkdir(BUCKET)
                break
            except Exception:  # noqa: BLE001 — not listening yet
                if time.monotonic() > deadline or proc.poll() is not None:
                    raise
                time.sleep(0.5)
        yield env, fs
    finally:
        proc.terminate()
        proc.wait(timeout=30)


def test_annotate_on_a_dask_cluster_into_s3(setup, s3_server, monkeypatch):
    s3_env, fs = s3_server
    tmp = setup["tmp"]
    env = {**setup["env"], **s3_env}
    cluster = Cluster(tmp / "s3", env)
    cluster.folder.mkdir()
    storage = f"s3://{BUCKET}/run1"
    try:
        cluster.start()
        with distributed.Client(cluster.address) as client:
            workers = set(client.scheduler_info()["workers"])
            t0 = time.time()
            proc = _annotate(env, setup["reuse"], storage, ["--executor", "dask", "--scheduler", cluster.address])
            assert proc.returncode == 0, proc.stdout[-4000:] + proc.stderr[-3000:]
            stream = client.get_task_stream(start=t0)
        for name, value in {**s3_env, "DAGSTER_HOME": env["DAGSTER_HOME"]}.items():
            monkeypatch.setenv(name, value)
        for name in ("EH_PG_HOST", "EH_PG_PORT", "EH_PG_DB", "EH_PG_USER", "EH_PG_PASSWORD", "EH_COMPUTE_LOG_DIR"):
            monkeypatch.setenv(name, env[name])
        with dg.DagsterInstance.get() as instance:
            runs = _dask_runs(instance, storage)
            _assert_materialized(instance, runs)
        _assert_steps_ran_on_workers(stream, runs, workers)
        # every object is a whole product (no temp names), and equals the in-process run's
        listed = sorted(p.split(f"{BUCKET}/run1/", 1)[1] for p in fs.find(f"{BUCKET}/run1"))
        assert listed == sorted(f"{a}/{c}.parquet" for a in (*UPSTREAM, *RUN) for c in CLIPS), listed
        from upath import UPath

        root = UPath(storage, key="testing", secret="testing", endpoint_url=s3_env["AWS_ENDPOINT_URL"])
        _assert_same_products(setup["reference"], root)
    finally:
        cluster.stop()


def test_backfill_through_the_server_with_the_dask_executor(setup, monkeypatch):
    """``eh backfill --all --executor dask``: the web server's daemon launches one run per clip
    (2 at a time, the instance's queue), each run's steps go to the Dask cluster."""
    from dagster_server import eh_ui_server

    from eh_assets.cli.graphql_client import DagsterGraphQL
    from eh_assets.defs.automation import AUTOMATION_SENSOR_NAME
    from eh_assets.defs.sensors import clip_folder_sensor

    tmp = setup["tmp"] / "backfill"
    tmp.mkdir()
    data, storage = tmp / "data", tmp / "storage"
    data.mkdir()
    shutil.copytree(setup["reuse"], storage)  # the upstream products, as if an earlier run made them
    env = {**setup["env"], "EH_DATA_ROOT": str(data), "EH_STORAGE_ROOT": str(storage)}
    cluster = Cluster(tmp, env)  # workers resolve the storage root from the same environment
    try:
        cluster.start()
        with distributed.Client(cluster.address) as client:
            workers = set(client.scheduler_info()["workers"])
            t0 = time.time()
            with eh_ui_server(env, tmp / "ui.log") as (base, _proc):
                graphql = DagsterGraphQL(f"{base}/graphql")
                repository = graphql.asset_repository("clip_manifest")
                for sensor in (clip_folder_sensor.name, AUTOMATION_SENSOR_NAME):  # only the backfill's runs
                    assert graphql.stop_sensor(repository, sensor) == "STOPPED"
                for clip in CLIPS:
                    (data / clip).symlink_to(PROJECT_ROOT / "data_samples" / clip, target_is_directory=True)
                proc = subprocess.run(
                    [sys.executable, "-m", "eh_assets.cli", "backfill", "--assets", ",".join(RUN), "--all",
                     "--data-root", str(data), "--url", f"{base}/graphql", "--poll", "2", "--timeout",
                     str(RUN_TIMEOUT_S), "--executor", "dask", "--scheduler", cluster.address],
                    cwd=PROJECT_ROOT, env=env, capture_output=True, text=True, timeout=RUN_TIMEOUT_S + 60)
                output = proc.stdout + proc.stderr
                assert proc.returncode == 0, output + "\n--- server log:\n" + (tmp / "ui.log").read_text()[-3000:]
                assert all(f"{name}: 2/2 materialized" in output for name in RUN), output
            stream = client.get_task_stream(start=t0)
        for name in ("DAGSTER_HOME", "EH_PG_HOST", "EH_PG_PORT", "EH_PG_DB", "EH_PG_USER", "EH_PG_PASSWORD",
                     "EH_COMPUTE_LOG_DIR"):
            monkeypatch.setenv(name, env[name])
        with dg.DagsterInstance.get() as instance:
            runs = [r for r in instance.get_runs() if r.tags.get("dagster/backfill")]
            assert {r.tags["dagster/partition"] for r in runs} == set(CLIPS)
            assert all(r.status == dg.DagsterRunStatus.SUCCESS for r in runs)
            assert all(r.run_config["execution"]["config"]["dask"]["cluster"]["existing"]["address"]
                       == cluster.address for r in runs)
        _assert_steps_ran_on_workers(stream, runs, workers)
        _assert_same_products(setup["reference"], storage)
    finally:
        cluster.stop()
