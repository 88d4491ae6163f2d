"""Dask executor: overhead against in-process on one clip, and 1 vs 2 workers on the two sample clips.

    PYTHONPATH=. .venv/bin/python benchmarks/dask_scaling.py            # boxes_2d + poses_2d (default)
    PYTHONPATH=. .venv/bin/python benchmarks/dask_scaling.py --asset poses_3d_refined

Every run is a real ``eh annotate`` process against a fresh instance (SQLite, the project's
dagster.yaml) and a real ``dask scheduler`` / ``dask worker`` cluster on loopback (one thread per
worker, no nanny). Products upstream of boxes_2d (clip_manifest, camera_poses from the clips'
ground-truth calibration, cylinders) are written once by eh_core and passed with ``--reuse``,
so the SfM of camera_poses (minutes per clip) is left out; ``--asset`` picks how far down the
graph the runs go.

Rows:
  in_process, 1 clip       ``eh annotate --clip tagging_s01`` (the default executor)
  dask 1 worker, 1 clip    the same with ``--executor dask`` (overhead: task submission, each
                           worker loading the code location once, events through the instance)
  dask 1/2 workers, 2 clips  one ``eh annotate --clip`` process per clip, both at once against
                           the same scheduler (what a backfill with 2 runs at a time does): a
                           clip's steps form a chain, so two workers help across clips.
Wall-clock seconds of the whole command (start to exit), so imports count, as a user sees them.
"""

from __future__ import annotations

import argparse
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
BIN = Path(sys.executable).parent
CLIPS = ("tagging_s01", "fencing_s02")


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _write_upstream(root: Path) -> None:
    import dagster as dg

    from eh_assets.defs.io_manager import product_path, write_product
    from eh_core.camera_poses import camera_poses_from_ground_truth
    from eh_core.capture.layout import read_manifest
    from eh_core.cylinders import CylinderSettings, compute_cylinders

    for clip in CLIPS:
        folder = ROOT / "data_samples" / clip
        manifest = read_manifest(folder)
        poses = camera_poses_from_ground_truth(folder)
        cylinders = compute_cylinders(poses, {str(k): int(v) for k, v in manifest.wearers.items()}, CylinderSettings())
        for name, product in (("clip_manifest", manifest), ("camera_poses", poses), ("cylinders", cylinders)):
            write_product(product, product_path(root, dg.AssetKey(name), clip),
                          {b"eh.asset_key": name.encode(), b"eh.partition": clip.encode()})


class Cluster:
    def __init__(self, workers: int, env: dict[str, str], logs: Path) -> None:
        self.address = f"tcp://127.0.0.1:{_port()}"
        self.env, self.logs, self.procs = env, logs, []
        self._spawn("scheduler", "--host", "127.0.0.1", "--port", self.address.rsplit(":", 1)[1], "--no-dashboard")
        for i in range(workers):
            self._spawn("worker", self.address, "--nthreads", "1", "--no-nanny", "--no-dashboard", "--name", f"w{i}")
        from distributed import Client

        with Client(self.address, timeout=120) as client:
            client.wait_for_workers(workers, timeout=300)

    def _spawn(self, *args: str) -> None:
        log = (self.logs / f"{args[0]}-{len(self.procs)}.log").open("w")
        self.procs.append(subprocess.Popen([str(BIN / "dask"), *args], cwd=ROOT, env=self.env, stdout=log,
                                           stderr=subprocess.STDOUT))

    def stop(self) -> None:
        for p in self.procs:
            p.terminate()
        for p in self.procs:
            p.wait(timeout=60)


def _annotate(env, clips, storage, reuse, asset, extra) -> list[subprocess.Popen]:
    return [subprocess.Popen([sys.executable, "-m", "eh_assets.cli", "annotate", str(ROOT / "data_samples"),
                              "--clip", clip, "--asset", asset, "--reuse", str(reuse), "--storage-root", str(storage),
                              *extra], cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
            for clip in clips]


def _timed(env, clips, storage, reuse, asset, extra) -> float:
    start = time.perf_counter()
    procs = _annotate(env, clips, storage, reuse, asset, extra)
    for p in procs:
        out, _ = p.communicate()
        if p.returncode:
            raise SystemExit(f"eh annotate failed ({p.returncode}):\n{out[-3000:]}")
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--asset", default="poses_2d", help="run this asset and what it needs (default poses_2d)")
    args = parser.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="eh-dask-bench-"))
    try:
        reuse = tmp / "upstream"
        _write_upstream(reuse)
        env = {**os.environ, "EH_PROJECT_ROOT": str(ROOT), "PYTHONPATH": str(ROOT),
               "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
        env.pop("EH_STORAGE_ROOT", None)
        rows = []

        def home(name: str) -> dict[str, str]:
            folder = tmp / name
            folder.mkdir()
            return {**env, "DAGSTER_HOME": str(folder)}

        rows.append(("in_process", 1, 1, _timed(home("h1"), CLIPS[:1], tmp / "s1", reuse, args.asset, [])))
        for workers in (1, 2):
            run_env = home(f"h-dask{workers}")
            logs = tmp / f"logs{workers}"
            logs.mkdir()
            cluster = Cluster(workers, run_env, logs)
            try:
                dask = ["--executor", "dask", "--scheduler", cluster.address]
                if workers == 1:
                    rows.append(("dask", 1, 1, _timed(run_env, CLIPS[:1], tmp / "s2", reuse, args.asset, dask)))
                rows.append(("dask", workers, 2, _timed(run_env, CLIPS, tmp / f"s3-{workers}", reuse, args.asset, dask)))
            finally:
                cluster.stop()
        print(f"\neh annotate --asset {args.asset} (upstream of boxes_2d reused), wall-clock seconds\n")
        print(f"{'executor':<12}{'workers':>8}{'clips':>6}{'seconds':>9}  note")
        base = rows[0][3]
        two = {w: s for e, w, c, s in rows if e == "dask" and c == 2}
        for executor, workers, clips, seconds in rows:
            note = ""
            if executor == "dask" and clips == 1:
                note = f"overhead vs in_process: {seconds - base:+.1f} s ({seconds / base:.2f}x)"
            if executor == "dask" and clips == 2 and workers == 2:
                note = f"speed-up vs 1 worker: {two[1] / seconds:.2f}x"
            print(f"{executor:<12}{workers:>8}{clips:>6}{seconds:>9.1f}  {note}")
        print(f"\nmachine: {os.cpu_count()} logical CPUs; load average at the end {os.getloadavg()[0]:.1f}")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
