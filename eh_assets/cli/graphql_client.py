"""A small client for the Dagster web server's GraphQL API: what ``eh backfill`` and the tests need.

Why not ``dagster_graphql.DagsterGraphQLClient``: in 1.13 it submits job runs, reloads code
locations and shuts them down, but has no partition backfills and no dynamic partitions. The
queries below are plain GraphQL over ``requests`` (installed with dagster), against the schema of
the installed ``dagster-graphql``.

Every method raises :class:`DagsterGraphQLError` with the server's message when the server
answers with an error (``errors`` in the reply, or a ``...Error`` typename), so a CLI can print
it and exit non-zero.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

import requests

DEFAULT_URL = "http://127.0.0.1:3000/graphql"

# Backfill statuses (BulkActionStatus) after which nothing more happens.
TERMINAL_OK = {"COMPLETED", "COMPLETED_SUCCESS"}
TERMINAL_FAILED = {"FAILED", "COMPLETED_FAILED", "CANCELED"}


class DagsterGraphQLError(RuntimeError):
    """The server refused a request or answered with an error."""


@dataclasses.dataclass(frozen=True)
class Repository:
    """Where an asset is defined: ``RepositorySelector`` of the GraphQL API."""

    location: str
    name: str

    def selector(self) -> dict[str, str]:
        return {"repositoryLocationName": self.location, "repositoryName": self.name}


@dataclasses.dataclass(frozen=True)
class AssetProgress:
    """Partition counts of one asset in a backfill."""

    asset: str
    targeted: int
    in_progress: int
    materialized: int
    failed: int


@dataclasses.dataclass(frozen=True)
class BackfillState:
    """One poll of a backfill: its status and the per-asset counts."""

    backfill_id: str
    status: str
    assets: tuple[AssetProgress, ...]
    error: str = ""

    @property
    def done(self) -> bool:
        return self.status in TERMINAL_OK | TERMINAL_FAILED

    @property
    def succeeded(self) -> bool:
        # COMPLETED is also the status of a backfill whose runs failed in older servers; the
        # counts decide then.
        return self.status in TERMINAL_OK and not any(a.failed for a in self.assets)

    def summary(self) -> str:
        parts = [
            f"{a.asset}: {a.materialized}/{a.targeted} materialized, {a.in_progress} running, {a.failed} failed"
            for a in self.assets
        ]
        return f"backfill {self.backfill_id} {self.status}" + (f" ({'; '.join(parts)})" if parts else "")


def _key_input(asset: str | Sequence[str]) -> dict[str, list[str]]:
    """``"a/b"`` or ``["a", "b"]`` -> GraphQL ``AssetKeyInput``."""
    path = asset.split("/") if isinstance(asset, str) else list(asset)
    return {"path": path}


class DagsterGraphQL:
    """The GraphQL endpoint of one Dagster web server (``http://host:port/graphql``)."""

    def __init__(self, url: str = DEFAULT_URL, timeout_s: float = 30.0):
        self.url = url
        self.timeout_s = timeout_s
        self._session = requests.Session()

    def query(self, query: str, variables: Mapping[str, Any] | None = None) -> dict[str, Any]:
        """Run one query or mutation; the ``data`` of the reply."""
        try:
            reply = self._session.post(
                self.url, json={"query": query, "variables": dict(variables or {})}, timeout=self.timeout_s
            )
        except requests.RequestException as exc:
            raise DagsterGraphQLError(f"{self.url}: cannot reach the Dagster web server ({exc})") from exc
        if reply.status_code != 200:
            raise DagsterGraphQLError(f"{self.url}: HTTP {reply.status_code}: {reply.text[:500]}")
        body = reply.json()
        if body.get("errors"):
            raise DagsterGraphQLError(f"{self.url}: {'; '.join(e.get('message', str(e)) for e in body['errors'])}")
        return body["data"]

    # ------------------------------------------------------------------ assets and partitions
    def asset_repository(self, asset: str | Sequence[str]) -> Repository:
        """The code location and repository that define ``asset``."""
        data = self.query(
            """query ($key: AssetKeyInput!) { assetNodeOrError(assetKey: $key) {
                 __typename ... on AssetNode { repository { name location { name } } }
                 ... on Error { message } } }""",
            {"key": _key_input(asset)},
        )["assetNodeOrError"]
        _raise_if_error(data, f"asset {asset}")
        return Repository(location=data["repository"]["location"]["name"], name=data["repository"]["name"])

    def partition_keys(self, asset: str | Sequence[str]) -> list[str]:
        """The partition keys of ``asset`` (dynamic partitions: those registered now)."""
        data = self.query(
            """query ($key: AssetKeyInput!) { assetNodeOrError(assetKey: $key) {
                 __typename ... on AssetNode { partitionKeys } ... on Error { message } } }""",
            {"key": _key_input(asset)},
        )["assetNodeOrError"]
        _raise_if_error(data, f"asset {asset}")
        return list(data["partitionKeys"] or [])

    def add_dynamic_partition(self, repository: Repository, partitions_def: str, key: str) -> None:
        """Register ``key`` in the dynamic partitions ``partitions_def`` (no-op if present)."""
        data = self.query(
            """mutation ($repo: RepositorySelector!, $def: String!, $key: String!) {
                 addDynamicPartition(repositorySelector: $repo, partitionsDefName: $def, partitionKey: $key) {
                   __typename ... on Error { message } } }""",
            {"repo": repository.selector(), "def": partitions_def, "key": key},
        )["addDynamicPartition"]
        if data["__typename"] == "DuplicateDynamicPartitionError":
            return
        _raise_if_error(data, f"adding partition {key!r} to {partitions_def!r}")

    def materialized_partitions(self, asset: str | Sequence[str]) -> dict[str, list[str]]:
        """Partition -> run ids of the materializations of ``asset`` the event log holds."""
        data = self.query(
            """query ($key: AssetKeyInput!) { assetOrError(assetKey: $key) {
                 __typename ... on Asset { assetMaterializations(limit: 1000) { partition runId } }
                 ... on Error { message } } }""",
            {"key": _key_input(asset)},
        )["assetOrError"]
        _raise_if_error(data, f"asset {asset}")
        runs: dict[str, list[str]] = {}
        for event in data["assetMaterializations"]:
            runs.setdefault(event["partition"], []).append(event["runId"])
        return runs

    # ------------------------------------------------------------------ backfills
    def launch_partition_backfill(
        self,
        assets: Iterable[str | Sequence[str]],
        partitions: Sequence[str],
        tags: Mapping[str, str] | None = None,
        title: str | None = None,
        run_config: Mapping[str, Any] | None = None,
    ) -> str:
        """Launch an asset backfill of ``assets`` x ``partitions``; its id. ``run_config``: every
        run's config (e.g. the ``execution`` entry that picks the executor)."""
        params: dict[str, Any] = {
            "assetSelection": [_key_input(a) for a in assets],
            "partitionNames": list(partitions),
            "tags": [{"key": k, "value": v} for k, v in (tags or {}).items()],
        }
        if title:
            params["title"] = title
        if run_config:
            params["runConfigData"] = dict(run_config)
        data = self.query(
            """mutation ($params: LaunchBackfillParams!) { launchPartitionBackfill(backfillParams: $params) {
                 __typename ... on LaunchBackfillSuccess { backfillId }
                 ... on PartitionKeysNotFoundError { message partitionKeys }
                 ... on Error { message } } }""",
            {"params": params},
        )["launchPartitionBackfill"]
        _raise_if_error(data, "launchPartitionBackfill")
        return data["backfillId"]

    def backfill_state(self, backfill_id: str) -> BackfillState:
        """Status and per-asset counts of a backfill."""
        data = self.query(
            """query ($id: String!) { partitionBackfillOrError(backfillId: $id) {
                 __typename ... on PartitionBackfill { id status error { message }
                   assetBackfillData { assetBackfillStatuses {
                     ... on AssetPartitionsStatusCounts { assetKey { path } numPartitionsTargeted
                         numPartitionsInProgress numPartitionsMaterialized numPartitionsFailed }
                     ... on UnpartitionedAssetStatus { assetKey { path } inProgress materialized failed } } } }
                 ... on Error { message } } }""",
            {"id": backfill_id},
        )["partitionBackfillOrError"]
        _raise_if_error(data, f"backfill {backfill_id}")
        progress = []
        for s in (data.get("assetBackfillData") or {}).get("assetBackfillStatuses") or []:
            name = "/".join(s["assetKey"]["path"])
            if "numPartitionsTargeted" in s:
                progress.append(AssetProgress(name, s["numPartitionsTargeted"], s["numPartitionsInProgress"],
                                              s["numPartitionsMaterialized"], s["numPartitionsFailed"]))
            else:
                progress.append(AssetProgress(name, 1, int(s["inProgress"]), int(s["materialized"]), int(s["failed"])))
        error = (data.get("error") or {}).get("message", "")
        return BackfillState(backfill_id, data["status"], tuple(progress), error)

    def wait_for_backfill(
        self,
        backfill_id: str,
        timeout_s: float = 3600.0,
        poll_s: float = 2.0,
        on_progress: Callable[[BackfillState], None] | None = None,
    ) -> BackfillState:
        """Poll until the backfill reaches a terminal status; ``on_progress`` sees every change."""
        deadline = time.monotonic() + timeout_s
        last: BackfillState | None = None
        while True:
            state = self.backfill_state(backfill_id)
            if on_progress is not None and state != last:
                on_progress(state)
            last = state
            if state.done:
                return state
            if time.monotonic() > deadline:
                raise TimeoutError(f"{state.summary()}: not finished after {timeout_s:.0f} s")
            time.sleep(poll_s)

    # ------------------------------------------------------------------ sensors
    def stop_sensor(self, repository: Repository, sensor: str) -> str:
        """Stop a sensor (e.g. the automation sensor in CI); its new status."""
        data = self.query(
            """query ($sel: SensorSelector!) { sensorOrError(sensorSelector: $sel) {
                 __typename ... on Sensor { id jobOriginId sensorState { selectorId status } }
                 ... on Error { message } } }""",
            {"sel": {**repository.selector(), "sensorName": sensor}},
        )["sensorOrError"]
        _raise_if_error(data, f"sensor {sensor}")
        if data["sensorState"]["status"] == "STOPPED":
            return "STOPPED"
        stopped = self.query(
            """mutation ($id: String, $origin: String, $sel: String) {
                 stopSensor(id: $id, jobOriginId: $origin, jobSelectorId: $sel) {
                   __typename ... on StopSensorMutationResult { instigationState { status } }
                   ... on Error { message } } }""",
            {"id": data["id"], "origin": data["jobOriginId"], "sel": data["sensorState"]["selectorId"]},
        )["stopSensor"]
        _raise_if_error(stopped, f"stopping sensor {sensor}")
        return stopped["instigationState"]["status"]


def _raise_if_error(node: Mapping[str, Any], what: str) -> None:
    typename = node.get("__typename", "")
    if typename.endswith("Error") or typename in ("InvalidSubsetError", "RunConfigValidationInvalid",
                                                  "PipelineNotFoundError", "RunConflict"):
        detail = node.get("message") or typename
        if node.get("partitionKeys"):
            detail += f" {node['partitionKeys']}"
        raise DagsterGraphQLError(f"{what}: {typename}: {detail}")
