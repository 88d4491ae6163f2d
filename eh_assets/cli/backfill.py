"""``eh backfill``: a partition backfill on a *running* Dagster instance (``eh ui`` / ``dagster dev``
or a deployment), launched through the web server's GraphQL API and followed until it ends.

``make run`` / ``eh annotate`` stay in-process; this command is for CI and shared instances,
where the runs must show in the UI's history and go through the instance's run queue.
Clips not yet registered as partitions (the folder sensor may not have ticked yet) are added
first with ``addDynamicPartition``.

Exit codes: 0 every partition materialized; 1 the backfill failed or was canceled; 2 bad
arguments or an unreachable / refusing server; 3 timed out while waiting.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer


def backfill(
    assets: Annotated[
        str,
        typer.Option("--assets", "-a", help="Comma-separated asset keys (a/b for a nested key), e.g. clip_manifest."),
    ],
    clips: Annotated[
        list[str] | None, typer.Option("--clips", "-c", help="Partition keys (clips); repeatable.")
    ] = None,
    all_clips: Annotated[
        bool, typer.Option("--all", help="Every clip under the data root (registered first if missing).")
    ] = False,
    data_root: Annotated[
        Path | None, typer.Option(help="With --all: the data root. Default: $EH_DATA_ROOT, else data_samples/.")
    ] = None,
    url: Annotated[str, typer.Option(help="GraphQL endpoint of the Dagster web server.")] = "http://127.0.0.1:3000/graphql",
    timeout: Annotated[float, typer.Option(help="Seconds to wait for the backfill to finish.")] = 3600.0,
    poll: Annotated[float, typer.Option(help="Seconds between status polls.")] = 2.0,
    no_wait: Annotated[bool, typer.Option("--no-wait", help="Launch and print the id only.")] = False,
    executor: Annotated[
        str | None, typer.Option(help="Where each run's steps run: in_process, multiprocess or dask "
                                      "(default: the code location's, multiprocess). docs/scaling.md.")
    ] = None,
    scheduler: Annotated[
        str | None, typer.Option(help="--executor dask: the scheduler's address, tcp://HOST:PORT "
                                      "(else each run starts a local Dask cluster).")
    ] = None,
) -> None:
    """Launch a partition backfill of ASSETS over CLIPS (or --all) on a running instance and wait for it."""
    from eh_assets.cli.graphql_client import DagsterGraphQL, DagsterGraphQLError
    from eh_assets.defs.partitions import CLIPS

    from eh_assets.defs.executors import execution_config

    run_config = None
    if executor is not None or scheduler is not None:
        try:
            run_config = execution_config(executor or "dask", scheduler)
        except ValueError as exc:
            _fail(str(exc), 2)
    keys = [a.strip() for a in assets.split(",") if a.strip()]
    if not keys:
        _fail("--assets names no asset", 2)
    if bool(clips) == all_clips:
        _fail("give either --clips KEY... or --all", 2)
    partitions = sorted(set(clips or ())) if clips else _data_root_clips(data_root)

    client = DagsterGraphQL(url)
    try:
        repository = client.asset_repository(keys[0])
        registered = set(client.partition_keys(keys[0]))
        missing = [p for p in partitions if p not in registered]
        if missing and not all_clips:
            _fail(f"clips not registered on the server: {missing} (registered: {sorted(registered)})", 2)
        for key in missing:  # --all: the data root's clips the sensor has not added yet
            client.add_dynamic_partition(repository, CLIPS, key)
        if missing:
            typer.echo(f"registered {len(missing)} new partition(s): {', '.join(missing)}")
        backfill_id = client.launch_partition_backfill(
            keys, partitions, tags={"eh/command": "backfill"}, title=f"eh backfill {','.join(keys)}",
            run_config=run_config,
        )
    except DagsterGraphQLError as exc:
        _fail(str(exc), 2)
    typer.echo(f"launched backfill {backfill_id}: {', '.join(keys)} x {len(partitions)} clip(s) ({', '.join(partitions)})")
    if no_wait:
        return
    try:
        state = client.wait_for_backfill(
            backfill_id, timeout_s=timeout, poll_s=poll, on_progress=lambda s: typer.echo(s.summary())
        )
    except TimeoutError as exc:
        _fail(str(exc), 3)
    except DagsterGraphQLError as exc:
        _fail(str(exc), 2)
    if not state.succeeded:
        _fail(f"{state.summary()}{': ' + state.error if state.error else ''}", 1)
    typer.echo(f"backfill {backfill_id} succeeded")


def _data_root_clips(data_root: Path | None) -> list[str]:
    from eh_assets.paths import resolve_cli_path
    from eh_assets.defs.resources import data_root_resource
    from eh_core.capture import CaptureFormatError

    resource = data_root_resource(resolve_cli_path(data_root) if data_root is not None else None)
    try:
        return sorted(resource.captures())
    except CaptureFormatError as exc:
        _fail(str(exc), 2)
    raise AssertionError("unreachable")


def _fail(message: str, code: int) -> None:
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(code)
