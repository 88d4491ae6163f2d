"""``eh annotate``: register the clips as partitions and materialize every annotation asset for
each of them, in-process, against the persistent instance; then the ``egoformer`` group (the model
trained on every train clip once, then its per-clip and all-clip followers); then print one row
per asset x clip (clip ``-`` for an unpartitioned asset).

Dagster is imported inside the command so that ``eh --help`` stays quick."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer


def annotate(
    data_root: Annotated[
        Path | None,
        typer.Argument(help="Folder of capture folders. Default: $EH_DATA_ROOT, else data_samples/."),
    ] = None,
    clip: Annotated[
        list[str] | None, typer.Option("--clip", "-c", help="Only this clip (name or key); repeatable.")
    ] = None,
    storage_root: Annotated[
        str | None, typer.Option(help="Where products go: a path, or a URL such as s3://bucket/prefix. "
                                      "Default: $EH_STORAGE_ROOT, else .dagster/storage.")
    ] = None,
    asset: Annotated[
        list[str] | None,
        typer.Option("--asset", "-a", help="Only this asset and what it needs upstream; repeatable."),
    ] = None,
    verbose: Annotated[bool, typer.Option("--verbose", "-v", help="Show Dagster's run log.")] = False,
    estimators: Annotated[
        str | None,
        typer.Option(help="boxes_2d detector and poses_2d estimator: auto (default: simulated where a clip has "
                          "estimates/, else the shipped blazepose), simulated, blazepose, onnx."),
    ] = None,
    reuse: Annotated[
        Path | None,
        typer.Option(help="Another run's storage root: products upstream of boxes_2d are copied from it, not recomputed."),
    ] = None,
    sequence_config: Annotated[
        Path | None,
        typer.Option("--sequence-config", help="An official EgoHumans sequence YAML (INVALID_ARIAS, INVALID_EXOS, "
                     "CALIBRATION.MANUAL_*, ANCHOR_EGO_CAMERA) for the clips; default: the *.yaml in each "
                     "sequence folder."),
    ] = None,
    executor: Annotated[
        str, typer.Option(help="Where steps run: in_process (default), multiprocess (one machine) or dask "
                               "(a Dask cluster: --scheduler, else a local one). docs/scaling.md.")
    ] = "in_process",
    scheduler: Annotated[
        str | None, typer.Option(help="--executor dask: the scheduler's address, tcp://HOST:PORT.")
    ] = None,
) -> None:
    """Annotate every clip under DATA_ROOT: register partitions, materialize all assets, print a summary.

    After the per-clip annotation assets, the egoformer group runs: egoformer_model once over all
    registered clips (trained on the train clips), then egoformer_tracks per clip, then
    tracking_benchmark. --asset X runs X and everything it needs upstream.

    Exits 1 if any asset failed (or a check failed at ERROR severity; WARN checks are listed but
    do not fail the run), 2 for a bad data root, --clip or --asset.
    """
    import dagster as dg

    from eh_assets.cli.annotate_runner import annotate_clips, annotation_assets, find_clips, format_summary
    from eh_assets.cli.instance import ensure_pools, prepare_dagster_home
    from eh_assets.progress import print_progress_lines
    from eh_assets.paths import resolve_cli_path
    from eh_assets.defs.io_manager import SCRATCH_FOLDER
    from eh_assets.defs.resources import data_root_resource, storage_resource
    from eh_assets.run_health import fail_dead_runs
    from eh_core.calibration.settings import SFM_SCRATCH_PREFIX
    from eh_core.capture import CaptureFormatError
    from eh_core.scratch import remove_stale
    from eh_core.estimator_choice import CHOICES
    from eh_core.storage import is_url
    from eh_assets.defs.executors import execution_config

    root = resolve_cli_path(data_root) if data_root is not None else data_root_resource().resolved()
    storage_arg = None if storage_root is None else (
        storage_root if is_url(storage_root) else str(resolve_cli_path(storage_root)))
    try:
        execution_config(executor, scheduler)
    except ValueError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
    if estimators is not None and estimators not in CHOICES:
        typer.echo(f"error: --estimators must be one of {', '.join(CHOICES)}, got {estimators!r}", err=True)
        raise typer.Exit(2)
    if sequence_config is not None:
        sequence_config = resolve_cli_path(sequence_config)
        try:
            from eh_core.capture.sequence_config import read_sequence_config
            read_sequence_config(sequence_config)  # a bad file fails here, before anything runs
        except CaptureFormatError as exc:
            typer.echo(f"error: {exc}", err=True)
            raise typer.Exit(2) from None
    try:
        annotation_assets(asset or ())  # an unknown --asset fails here, before anything is touched
        clips = find_clips(root, clip or ())
    except (CaptureFormatError, ValueError) as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
    try:
        home = prepare_dagster_home()
    except FileNotFoundError as exc:  # a non-editable install run outside the repo
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
    typer.echo(f"Annotating {len(clips)} clip(s) from {root} (DAGSTER_HOME={home})")
    with dg.DagsterInstance.get() as instance:
        ensure_pools(instance)
        for run_id in fail_dead_runs(instance):  # killed earlier: would stay STARTED forever
            typer.echo(f"note: run {run_id} was left STARTED by a process that is gone; marked failed")
        store = storage_resource(storage_arg)
        if not store.is_url():  # SfM's scratch lives beside local products only
            for folder in remove_stale(store.resolved() / SCRATCH_FOLDER, SFM_SCRATCH_PREFIX):
                typer.echo(f"note: removed {folder}, the scratch folder of a run that was killed")
        with print_progress_lines():  # a line as each asset x clip starts and ends
            outcomes = annotate_clips(
                instance,
                root,
                list(clips),
                storage_root=storage_arg,
                log_level="INFO" if verbose else "CRITICAL",
                only=asset or (),
                estimators=estimators,
                reuse_root=resolve_cli_path(reuse) if reuse is not None else None,
                sequence_config=sequence_config,
                executor=executor,
                scheduler=scheduler,
            )
    typer.echo(format_summary(outcomes))
    if not all(o.ok for o in outcomes):
        raise typer.Exit(1)
