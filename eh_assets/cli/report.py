"""``eh report ...``: stored result products printed, without the UI.

* ``eh report tracking [--json]`` — the ``tracking_benchmark`` product (the paper's Table 1): one
  row per tracker and setting (``none``: no camera-motion compensation, the paper's;
  ``ego_motion``: it for every tracker) with IDF1, MOTA, MOTP, FP, FN, IDs, Rcll, Prcn, HOTA.
  ``--json`` prints a JSON list of those rows (ratios as fractions); otherwise a Markdown table.

Exits 2 when the product is missing or unreadable (the message names the file)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

report_app = typer.Typer(name="report", help="Print stored result products (Table 1, ...).", no_args_is_help=True)

TRACKING_COLUMNS = ("tracker", "setting", "name", "IDF1", "MOTA", "MOTP", "FP", "FN", "IDs", "Rcll", "Prcn", "HOTA")
"""The keys of each ``eh report tracking --json`` row."""


def tracking_rows(storage: Path) -> tuple[list[dict], list[str]]:
    """(rows with :data:`TRACKING_COLUMNS`, clips) of the ``tracking_benchmark`` product under ``storage``.
    FileNotFoundError / ValueError naming the file when it is missing or not that product."""
    import dagster as dg

    from eh_assets.defs.io_manager import product_path, read_product
    from eh_core.tracking.ego import TrackingBenchmark

    path = product_path(storage, dg.AssetKey("tracking_benchmark"), None)
    if not path.is_file():
        raise FileNotFoundError(f"no tracking_benchmark product ({path} not found): run `eh annotate` "
                                "(its egoformer stage) first")
    product = read_product(path, TrackingBenchmark)
    if not isinstance(product, TrackingBenchmark):
        raise ValueError(f"{path}: not a tracking_benchmark product ({type(product).__name__})")
    return [{k: r[k] for k in TRACKING_COLUMNS} for r in product.rows()], list(product.clips)


@report_app.command("tracking")
def tracking(
    as_json: Annotated[bool, typer.Option("--json", help="Print the rows as JSON instead of a Markdown table.")] = False,
    storage_root: Annotated[Path | None, typer.Option(
        help="Where products are. Default: $EH_STORAGE_ROOT, else .dagster/storage.")] = None,
) -> None:
    """Print Table 1 (the tracking_benchmark product): one row per tracker and setting."""
    from eh_assets.defs.resources import storage_resource
    from eh_assets.paths import resolve_cli_path

    storage = resolve_cli_path(storage_root) if storage_root is not None else storage_resource().resolved()
    try:
        rows, clips = tracking_rows(storage)
    except (FileNotFoundError, ValueError) as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
    if as_json:
        typer.echo(json.dumps(rows, indent=1))
        return
    typer.echo(f"Table 1 over {len(clips)} clip(s): {', '.join(clips) or '-'}")
    typer.echo("| tracker | ego-motion comp. | IDF1 | MOTA | MOTP | FP | FN | IDs | Rcll | Prcn | HOTA |")
    typer.echo("| --- | --- " + "| ---: " * 9 + "|")
    for r in rows:
        pct = {k: f"{100 * r[k]:.1f}" for k in ("IDF1", "MOTA", "MOTP", "Rcll", "Prcn", "HOTA")}
        typer.echo(f"| {r['name']} | {'yes' if r['setting'] == 'ego_motion' else 'no'} | {pct['IDF1']} | {pct['MOTA']} "
                   f"| {pct['MOTP']} | {r['FP']} | {r['FN']} | {r['IDs']} | {pct['Rcll']} | {pct['Prcn']} | {pct['HOTA']} |")
