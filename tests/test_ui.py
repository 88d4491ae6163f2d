"""`eh ui` starts the real Dagster web server on the project's instance and shuts down cleanly."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request

import pytest

# Generous: on a loaded 2-core CI box `dagster dev` (code server, webserver, daemon) can take 30 s+.
START_TIMEOUT_S = 150
STOP_TIMEOUT_S = 60


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _get_json(url: str, body: dict | None = None) -> dict | None:
    data = json.dumps(body).encode() if body is not None else None
    request = urllib.request.Request(url, data=data, headers={"Content-Type": "application/json"})
    try:
        with urllib.request.urlopen(request, timeout=10) as response:
            return json.loads(response.read())
    except (urllib.error.URLError, ConnectionError, TimeoutError, json.JSONDecodeError):
        return None


def _group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    return True


def _wait_for(what, proc, log, deadline):
    while time.monotonic() < deadline:
        value = what()
        if value:
            return value
        if proc.poll() is not None:
            pytest.fail(f"eh ui exited with {proc.returncode}:\n{log.read_text()[-3000:]}")
        time.sleep(0.5)
    pytest.fail(f"timed out after {START_TIMEOUT_S} s:\n{log.read_text()[-3000:]}")


def test_ui_serves_the_project_and_stops_cleanly(tmp_path):
    port = _free_port()
    home, data = tmp_path / "home", tmp_path / "data"
    data.mkdir()  # empty: the sensor skips instead of launching runs
    env = {**os.environ, "DAGSTER_HOME": str(home), "EH_DATA_ROOT": str(data), "EH_STORAGE_ROOT": str(tmp_path / "st")}
    log = tmp_path / "ui.log"
    with log.open("w") as out:
        proc = subprocess.Popen(
            [sys.executable, "-m", "eh_assets.cli", "ui", "--port", str(port)],
            env=env, stdout=out, stderr=subprocess.STDOUT, start_new_session=True,
        )
    base = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + START_TIMEOUT_S
        info = _wait_for(lambda: _get_json(f"{base}/server_info"), proc, log, deadline)
        assert "dagster_webserver_version" in info

        def assets():
            reply = _get_json(f"{base}/graphql", {"query": "{ assetNodes { assetKey { path } } }"})
            nodes = ((reply or {}).get("data") or {}).get("assetNodes") or []
            return [n["assetKey"]["path"] for n in nodes]

        assert ["clip_manifest"] in _wait_for(assets, proc, log, deadline)
        reply = _get_json(f"{base}/graphql", {"query": "{ instance { info } }"})
        assert str(home) in reply["data"]["instance"]["info"]  # the same DAGSTER_HOME as `eh annotate`
        assert (home / "dagster.yaml").is_symlink()
    finally:
        proc.send_signal(signal.SIGTERM)  # eh ui exec'd into dagster dev: this is dagster dev
        try:
            proc.wait(timeout=STOP_TIMEOUT_S)
        finally:
            stop = time.monotonic() + STOP_TIMEOUT_S
            while _group_alive(proc.pid) and time.monotonic() < stop:
                time.sleep(0.5)
            orphans = _group_alive(proc.pid)
            if orphans:
                os.killpg(proc.pid, signal.SIGKILL)
    assert not orphans, f"processes of `eh ui` outlived it:\n{log.read_text()[-3000:]}"
    assert "Dagster services shut down" in log.read_text()
