"""A throwaway PostgreSQL server on loopback for the tests of the Postgres instance
(dagster-postgres.yaml): the ``postgres`` fixture. A plain helper module (tests/ is on sys.path
through conftest.py), so that no test file imports another."""

from __future__ import annotations

import glob
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import pytest
from dagster_server import free_port


def _pg_bin(name: str) -> str | None:
    """A PostgreSQL server binary: PATH, else Debian's /usr/lib/postgresql/<version>/bin."""
    found = shutil.which(name)
    if found:
        return found
    candidates = sorted(glob.glob(f"/usr/lib/postgresql/*/bin/{name}"))
    return candidates[-1] if candidates else None


class LocalPostgres:
    """initdb + pg_ctl in a temporary folder, on 127.0.0.1:<free port>, password auth.

    As root (CI) the server runs as the ``postgres`` user that Debian's package creates:
    PostgreSQL refuses to run as root.
    """

    user, password, db = "eh", "eh-test-password", "dagster"

    def __init__(self) -> None:
        self.initdb, self.pg_ctl = _pg_bin("initdb"), _pg_bin("pg_ctl")
        self.port = free_port()
        self.folder = Path(tempfile.mkdtemp(prefix="eh-pg-", dir="/tmp"))
        self.as_user: list[str] = []
        if os.geteuid() == 0:
            self.as_user = ["runuser", "-u", "postgres", "--"]
            shutil.chown(self.folder, "postgres")

    def _run(self, *args: str) -> None:
        proc = subprocess.run([*self.as_user, *args], capture_output=True, text=True, timeout=120)
        if proc.returncode:
            raise RuntimeError(f"{' '.join(args)} failed ({proc.returncode}): {proc.stdout}{proc.stderr}")

    def start(self) -> None:
        pwfile = self.folder / "pw"
        pwfile.write_text(self.password + "\n")
        if self.as_user:
            shutil.chown(pwfile, "postgres")
        data = self.folder / "data"
        self._run(self.initdb, "-D", str(data), "-U", self.user, f"--pwfile={pwfile}",
                  "--auth=scram-sha-256", "-E", "UTF8", "--no-sync")
        options = f"-p {self.port} -c listen_addresses=127.0.0.1 -k {self.folder} -c fsync=off"
        self._run(self.pg_ctl, "-D", str(data), "-o", options, "-l", str(self.folder / "server.log"), "-w", "start")
        import psycopg2

        conn = psycopg2.connect(host="127.0.0.1", port=self.port, user=self.user, password=self.password,
                                dbname="postgres")
        try:
            conn.autocommit = True  # CREATE DATABASE refuses to run inside a transaction
            conn.cursor().execute(f"CREATE DATABASE {self.db}")
        finally:
            conn.close()

    def stop(self) -> None:
        try:
            if (self.folder / "data" / "postmaster.pid").exists():
                self._run(self.pg_ctl, "-D", str(self.folder / "data"), "-m", "fast", "-w", "stop")
        finally:
            shutil.rmtree(self.folder, ignore_errors=True)

    def env(self) -> dict[str, str]:
        return {"EH_PG_HOST": "127.0.0.1", "EH_PG_PORT": str(self.port), "EH_PG_DB": self.db,
                "EH_PG_USER": self.user, "EH_PG_PASSWORD": self.password}


def serve():
    """Start a LocalPostgres, yield it, stop it; skips (with the reason) where it cannot run."""
    pytest.importorskip("dagster_postgres", reason="dagster-postgres is not installed (pip install -e '.[dev]')")
    server = LocalPostgres()
    if not (server.initdb and server.pg_ctl):
        pytest.skip("PostgreSQL server binaries (initdb, pg_ctl) not found: apt-get install postgresql")
    if server.as_user and shutil.which("runuser") is None:
        pytest.skip("running as root without runuser: cannot start PostgreSQL as the postgres user")
    try:
        server.start()
    except (RuntimeError, KeyError, LookupError) as exc:  # KeyError/LookupError: no postgres user
        server.stop()
        pytest.skip(f"cannot start a local PostgreSQL server: {exc}")
    except BaseException:
        server.stop()
        raise
    try:
        yield server
    finally:
        server.stop()


@pytest.fixture
def postgres():
    yield from serve()


@pytest.fixture(scope="module")
def postgres_module():
    """One server for every test of a module."""
    yield from serve()
