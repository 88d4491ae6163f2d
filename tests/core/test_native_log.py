"""eh_core.native_log: glog lines of pycolmap / Ceres on fd 2 go through Python logging, counted.

The Ceres step-rejection line is emitted by glog itself (pycolmap.logging.warning, C++, straight
to fd 2) from code whose file name is Ceres's levenberg_marquardt_strategy.cc, so the line has
the exact prefix Ceres's own has; the real-Ceres case is a refinement with an infinite 2D point, whose
residual-block warning Ceres prints over several lines."""

import logging

import numpy as np
import pycolmap
import pytest

from eh_core.calibration.colmap_db import colmap_log
from eh_core.native_log import ENV_CERES_LEVEL, capture_native_log, ceres_level, counting, forward

CERES_LINE = "Linear solver failure. Failed to compute a step: Eigen failure. Unable to perform dense Cholesky factorization."


def _emit_ceres_lines(n: int) -> None:
    code = compile(f"for _ in range({n}):\n    pycolmap.logging.warning({CERES_LINE!r})\n",
                   "/ceres/internal/ceres/levenberg_marquardt_strategy.cc", "exec")
    exec(code, {"pycolmap": pycolmap})


def test_ceres_lines_are_counted_and_quiet_by_default(capfd, caplog, monkeypatch):
    monkeypatch.delenv(ENV_CERES_LEVEL, raising=False)
    caplog.set_level(logging.DEBUG, logger="eh_core.native")
    with counting() as outer:
        with counting() as tally, capture_native_log():
            _emit_ceres_lines(3)
        _emit_ceres_lines(1)  # outside a capture: on stderr, not counted
    err = capfd.readouterr().err
    assert tally.ceres_solver_warnings == 3 and outer.ceres_solver_warnings == 3
    assert tally.warnings == tally.errors == tally.other == 0
    assert err.count("Linear solver failure") == 1  # only the uncaptured one
    records = [r for r in caplog.records if "Linear solver failure" in r.getMessage()]
    assert len(records) == 3 and {r.levelno for r in records} == {logging.DEBUG}
    assert tally.as_metadata()["ceres_solver_warnings"] == 3


def test_level_is_the_users_choice(caplog, monkeypatch):
    monkeypatch.setenv(ENV_CERES_LEVEL, "warning")
    caplog.set_level(logging.DEBUG, logger="eh_core.native")
    with capture_native_log():
        _emit_ceres_lines(2)
    assert [r.levelno for r in caplog.records if "Cholesky" in r.getMessage()] == [logging.WARNING] * 2
    monkeypatch.setenv(ENV_CERES_LEVEL, "LOUD")
    with pytest.raises(ValueError, match=ENV_CERES_LEVEL):
        ceres_level()


def test_real_ceres_warning_goes_through_logging(capfd, caplog):
    """An infinite 2D point: Ceres's residual_block.cc warning (multi-line) inside colmap_log."""
    caplog.set_level(logging.DEBUG, logger="eh_core.native")
    rng = np.random.default_rng(0)
    camera = pycolmap.Camera.create_from_model_name(0, "PINHOLE", 100.0, 200, 200)
    options = pycolmap.AbsolutePoseRefinementOptions()
    options.refine_focal_length = False
    options.refine_extra_params = False
    X = np.c_[rng.normal(0, 1, (20, 2)), np.full(20, 5.0)]
    x = rng.uniform(0, 200, (20, 2))
    x[0] = np.inf
    with counting() as tally, colmap_log(False):
        pycolmap.refine_absolute_pose(pycolmap.Rigid3d(), x, X, np.ones(20, bool), camera, options)
    assert capfd.readouterr().err == ""
    assert tally.warnings >= 1 and tally.other == 0  # continuation lines belong to their record
    assert any("residual_block.cc" in r.getMessage() and "\n" in r.getMessage() for r in caplog.records)


def test_forward_parses_glog_and_other_lines(caplog):
    caplog.set_level(logging.DEBUG, logger="eh_core.native")
    text = ("stray text\n"
            "W20261218 05:05:06.321752 139731878005632 levenberg_marquardt_strategy.cc:123] " + CERES_LINE + "\n"
            "E20261218 05:05:06.321752 139731878005632 bundle_adjustment.cc:9] bad\n  second line\n"
            "I20261218 05:05:06.321752 1 sift.cc:1] info\n")
    counts = forward(text, ceres=logging.DEBUG)
    assert (counts.lines, counts.ceres_solver_warnings, counts.errors, counts.other) == (4, 1, 1, 1)
    levels = {r.getMessage().split(":")[0]: r.levelno for r in caplog.records}
    assert levels["bundle_adjustment.cc"] == logging.ERROR and levels["stray text"] == logging.WARNING
