"""The ``eh`` command. Each command is a module here; a command family (``eh eval ...``,
``eh export ...``) is a ``typer.Typer()`` in its own module, added with ``app.add_typer``."""

from __future__ import annotations

from typing import Annotated

import typer

from eh_assets.cli.annotate import annotate
from eh_assets.cli.backfill import backfill
from eh_assets.cli.doctor import doctor, version_callback
from eh_assets.cli.detect import detect
from eh_assets.cli.evaluate import eval_app
from eh_assets.cli.export import export_app
from eh_assets.cli.importers import import_app
from eh_assets.cli.models import models_app
from eh_assets.cli.report import report_app
from eh_assets.cli.synth import synth
from eh_assets.cli.track import track_app
from eh_assets.cli.ui import ui
from eh_assets.paths import PATH_RULE

app = typer.Typer(
    name="eh",
    help="EgoHumans pipeline: multi-human 3D annotation of egocentric captures, as Dagster assets.\n\n"
    + PATH_RULE
    + " Exit codes: 0 done, 1 a run or check failed, 2 bad input (the message names the file); eh backfill: 3 timeout.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_show_locals=False,
)


@app.callback()
def main(
    version: Annotated[bool, typer.Option("--version", callback=version_callback, is_eager=True,
                                          help="Print the versions that matter and exit.")] = False,
) -> None:
    """EgoHumans pipeline: multi-human 3D annotation of egocentric captures, as Dagster assets."""


app.command()(annotate)
app.command()(ui)
app.command()(synth)
app.command()(backfill)
app.command()(doctor)
app.command()(detect)
app.add_typer(eval_app, name="eval")
app.add_typer(export_app, name="export")
app.add_typer(track_app, name="track")
app.add_typer(models_app, name="models")
app.add_typer(import_app, name="import")
app.add_typer(report_app, name="report")

__all__ = ["app"]
