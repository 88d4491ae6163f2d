"""``eh synth``: write a synthetic capture (known ground truth) with ``eh_core.synth``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from eh_assets.paths import resolve_cli_path


def synth(
    out_dir: Annotated[Path, typer.Argument(help="Folder to write the capture into.")],
    scene: Annotated[str, typer.Option(help="Activity, e.g. tagging, fencing, volleyball.")],
    seed: Annotated[int, typer.Option(help="Random seed (same seed, same capture).")],
    frames: Annotated[int | None, typer.Option(help="Frames T.")] = None,
    people: Annotated[int | None, typer.Option(help="People P, each wearing Aria glasses.")] = None,
    exo: Annotated[int | None, typer.Option(help="Exo cameras.")] = None,
    size: Annotated[str | None, typer.Option(help="Image size preset (tiny, sample, bench, full).")] = None,
    split: Annotated[str | None, typer.Option(help="train or test.")] = None,
    layout: Annotated[str | None, typer.Option(help="ours (default: sensor-oriented Aria images, MPS) or release "
                                               "(the EgoHumans release's layout: upright Aria images, COLMAP model, "
                                               "alignment files, processed_data, sequence YAML).")] = None,
) -> None:
    """Synthesize a capture in the EgoHumans layout under OUT_DIR and print its folder."""
    from eh_core.capture import CaptureFormatError
    from eh_core.synth import synthesize  # imported here: the rest of the CLI works without it

    # Only what was given: eh_core.synth owns the defaults.
    given = {"frames": frames, "people": people, "exo": exo, "size": size, "split": split, "layout": layout}
    try:
        path = synthesize(resolve_cli_path(out_dir), scene=scene, seed=seed, **{k: v for k, v in given.items() if v is not None})
    except (CaptureFormatError, ValueError) as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
    typer.echo(str(path))
