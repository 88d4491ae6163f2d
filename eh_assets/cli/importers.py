"""``eh import ...``: other tools' capture folders as exo-only captures in our format.

``eh import pose2sim DEMO_DIR OUT_CLIP``: a Pose2Sim project (``calibration/*.qca.txt`` Qualisys
calibration + ``videos/camNN.mp4``) -> ``OUT_CLIP`` with every frame as JPEG and the exo
calibration as known (``eh_core.capture.pose2sim``, docs/capture-format.md)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from eh_assets.paths import resolve_cli_path

import_app = typer.Typer(name="import", help="Import other tools' captures as exo-only captures.", no_args_is_help=True)


@import_app.command("pose2sim")
def pose2sim(
    demo_dir: Annotated[Path, typer.Argument(help="Pose2Sim project folder (calibration/*.qca.txt, videos/camNN.mp4).")],
    out_clip: Annotated[Path, typer.Argument(help="Capture folder to write (must not exist).")],
    frames: Annotated[int | None, typer.Option(help="Only the first N frames of each video.")] = None,
    binning_factor: Annotated[int, typer.Option(help="Qualisys binning (Pose2Sim's binning_factor; 2 for 540p).")] = 1,
    jpeg_quality: Annotated[int, typer.Option(help="JPEG quality of the frames.")] = 95,
) -> None:
    """Write DEMO_DIR as the exo-only capture OUT_CLIP and print a summary. Exit 2 on bad input
    (the message names the file); nothing is left behind on failure."""
    from eh_core.capture import CaptureFormatError
    from eh_core.capture.pose2sim import import_pose2sim

    try:
        report = import_pose2sim(resolve_cli_path(demo_dir), resolve_cli_path(out_clip), max_frames=frames,
                                 binning_factor=binning_factor, jpeg_quality=jpeg_quality)
    except (CaptureFormatError, FileExistsError, ValueError) as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
    typer.echo(f"{report.capture_dir}: {len(report.cameras)} exo cameras ({', '.join(report.cameras)}), "
               f"{report.frames} frames at {report.fps:g} fps, calibration known (colmap/workplace)")
    for note in report.notes:
        typer.echo(f"note: {note}")
