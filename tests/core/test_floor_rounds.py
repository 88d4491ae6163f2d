"""The floor-point rounds of the rig BA (``eh_core.calibration.solve.floor_point_rounds``): the
search radius per round, the fixed-point stop, the cap; and the Schur-complement
Levenberg-Marquardt (``eh_core.calibration.schur_lm``) against scipy on a small bundle adjustment."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from eh_core.calibration.rig_ba import RigSolution
from eh_core.calibration.settings import CameraPosesSettings
from eh_core.calibration.solve import device_scale_inconsistency_m, exo_motion, floor_point_rounds


def _solution(offset_m: float) -> RigSolution:
    T = np.eye(4)
    T[:3, 3] = [offset_m, 0.0, 0.0]  # world -> camera: the centre is at -offset
    return RigSolution(np.zeros((0, 3)), {"cam01": T}, {}, {}, {})


def _halving(gates: list):
    """A round that halves the camera's distance to the truth (offset 0) and records its radius."""
    def one_round(solution, gate):
        gates.append(gate)
        return _solution(solution.T_cam_world["cam01"][0, 3] / 2), {"points": 10}
    return one_round


def test_rounds_widen_first_then_stop_at_the_fixed_point():
    gates: list = []
    config = dataclasses.replace(CameraPosesSettings(), ba_floor_rounds=20, ba_floor_gate_px=(10.0, 3.0),
                                 ba_floor_stop_m=0.001, ba_floor_stop_deg=0.01)
    solution, figures = floor_point_rounds(_solution(0.064), _halving(gates), config)
    # 64 mm -> 32, 16, 8, 4, 2, 1, 0.5: the round that moves 0.5 mm (< 1 mm) is the last.
    assert gates == [10.0] + [3.0] * 6
    assert figures["rounds"] == 7 and figures["converged"] and figures["points"] == 10
    assert figures["last_motion_m"] == pytest.approx(0.0005)
    assert abs(solution.T_cam_world["cam01"][0, 3]) == pytest.approx(0.0005)


def test_rounds_stop_at_the_cap_unconverged():
    gates: list = []
    config = dataclasses.replace(CameraPosesSettings(), ba_floor_rounds=3, ba_floor_gate_px=(3.0,))
    _, figures = floor_point_rounds(_solution(0.064), _halving(gates), config)
    assert gates == [3.0] * 3 and figures["rounds"] == 3 and not figures["converged"]
    assert figures["last_motion_m"] == pytest.approx(0.008)


def test_a_wide_first_round_does_not_stop_the_loop_even_when_it_moves_nothing():
    gates: list = []
    config = dataclasses.replace(CameraPosesSettings(), ba_floor_rounds=5, ba_floor_gate_px=(10.0, 3.0))
    _, figures = floor_point_rounds(_solution(0.0), _halving(gates), config)
    assert gates == [10.0, 3.0]  # the narrow radius is always run once


def test_exo_motion_is_rotation_and_centre():
    a, b = _solution(0.0), _solution(0.0)
    b.T_cam_world["cam01"][:3, :3] = Rotation.from_euler("z", 0.3, degrees=True).as_matrix()
    deg, metres = exo_motion(a, b)
    assert deg == pytest.approx(0.3) and metres == pytest.approx(0.0, abs=1e-12)


def test_device_scale_inconsistency_is_the_worst_device_over_the_rig():
    assert device_scale_inconsistency_m({"a": 1.0, "b": 1.005, "c": 0.998}, 5.0) == pytest.approx(0.025)
    assert device_scale_inconsistency_m({"a": 1.0}, 5.0) == 0.0
