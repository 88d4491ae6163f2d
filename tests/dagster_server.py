"""Start and stop a real Dagster web server + daemon (``eh ui`` -> ``dagster dev``) in tests.

Shared by tests/test_ui.py and tests/test_backfill_server.py. The server runs in its own
process group (``start_new_session``) so that stopping it can check that no process of the
group (webserver, daemon, code server, run workers) outlives it.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from collections.abc import Iterator, Mapping
from pathlib import Path

import pytest

# Generous: on a loaded 2-core CI box `dagster dev` (code server, webserver, daemon) can take 30 s+.
START_TIMEOUT_S = 150
STOP_TIMEOUT_S = 60


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def get_json(url: str, body: dict | None = None) -> dict | None:
    data = json.dumps(body).encode() if body is not None else None
    request = urllib.request.Request(url, data=data, headers={"Content-Type": "application/json"})
    try:
        with urllib.request.urlopen(request, timeout=10) as response:
            return json.loads(response.read())
    except (urllib.error.URLError, ConnectionError, TimeoutError, json.JSONDecodeError):
        return None


def group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    return True


def wait_for(what, proc, log: Path, deadline: float, timeout_s: float = START_TIMEOUT_S):
    """Poll ``what()`` until truthy; fail with the server's log if it exits or time runs out."""
    while time.monotonic() < deadline:
        value = what()
        if value:
            return value
        if proc.poll() is not None:
            pytest.fail(f"eh ui exited with {proc.returncode}:\n{log.read_text()[-3000:]}")
        time.sleep(0.5)
    pytest.fail(f"timed out after {timeout_s} s:\n{log.read_text()[-3000:]}")


def asset_paths(base: str) -> list[list[str]]:
    reply = get_json(f"{base}/graphql", {"query": "{ assetNodes { assetKey { path } } }"})
    nodes = ((reply or {}).get("data") or {}).get("assetNodes") or []
    return [n["assetKey"]["path"] for n in nodes]


def stop_group(proc: subprocess.Popen, log: Path) -> None:
    """SIGTERM ``eh ui`` (exec'd into dagster dev), wait, and fail if any process of its group survives."""
    proc.send_signal(signal.SIGTERM)
    try:
        proc.wait(timeout=STOP_TIMEOUT_S)
    finally:
        stop = time.monotonic() + STOP_TIMEOUT_S
        while group_alive(proc.pid) and time.monotonic() < stop:
            time.sleep(0.5)
        orphans = group_alive(proc.pid)
        if orphans:
            os.killpg(proc.pid, signal.SIGKILL)
    assert not orphans, f"processes of `eh ui` outlived it:\n{log.read_text()[-3000:]}"


@contextlib.contextmanager
def eh_ui_server(env: Mapping[str, str], log: Path, port: int | None = None) -> Iterator[tuple[str, subprocess.Popen]]:
    """``eh ui`` on a free loopback port; yields (base URL, process) once ``/server_info`` answers
    and the code location lists ``clip_manifest``. Stops the whole group on exit."""
    port = port or free_port()
    with log.open("w") as out:
        proc = subprocess.Popen(
            [sys.executable, "-m", "eh_assets.cli", "ui", "--port", str(port)],
            env=dict(env), stdout=out, stderr=subprocess.STDOUT, start_new_session=True,
        )
    base = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + START_TIMEOUT_S
        wait_for(lambda: get_json(f"{base}/server_info"), proc, log, deadline)
        wait_for(lambda: ["clip_manifest"] in asset_paths(base), proc, log, deadline)
        yield base, proc
    finally:
        stop_group(proc, log)
