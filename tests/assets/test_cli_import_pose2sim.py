"""``eh import pose2sim``: the Pose2Sim demo's first frame through the CLI; an existing output
folder is refused with exit 2."""

from __future__ import annotations

import pytest


@pytest.fixture()
def demo(realdata):
    path = realdata / "pose2sim" / "Demo_SinglePerson"
    if not path.is_dir():
        pytest.skip(f"{path} not present")
    return path


def test_the_cli_imports_and_refuses_an_existing_folder(demo, tmp_path):
    from typer.testing import CliRunner

    from eh_assets.cli import app

    runner = CliRunner()
    out = tmp_path / "clip"
    result = runner.invoke(app, ["import", "pose2sim", str(demo), str(out), "--frames", "1"])
    assert result.exit_code == 0, result.output
    assert "4 exo cameras" in result.output and "1 frames at 60 fps" in result.output
    assert sorted(p.name for p in (out / "exo" / "cam01" / "images").iterdir()) == ["00001.jpg"]
    again = runner.invoke(app, ["import", "pose2sim", str(demo), str(out)])
    assert again.exit_code == 2 and "already exists" in again.output
