"""The frames that calibrate a device (``calibration_rows``): a fixed budget, the floor points'
frame pairs kept among them, and every frame when the clip fits the budget."""

import numpy as np
import pytest

from eh_core.calibration.floor_points import FloorPointsSettings
from eh_core.calibration.reconstruction import calibration_rows
from eh_core.calibration.settings import CameraPosesError, CameraPosesSettings, check_settings
from eh_core.calibration.vio import EgoDevice
from eh_core.cameras.colmap_lens import ColmapLens

OFFSETS = FloorPointsSettings().frame_offsets


def test_a_clip_within_the_budget_uses_every_frame():
    frames = np.arange(60)
    assert np.array_equal(calibration_rows(frames, 60, OFFSETS), np.arange(60))
    assert np.array_equal(calibration_rows(frames, 0, OFFSETS), np.arange(60))  # 0: every frame


def test_a_long_clip_keeps_the_budget_and_the_floor_pairs():
    frames = np.arange(600)
    rows = calibration_rows(frames, 60, OFFSETS)
    assert len(rows) <= 60 and len(rows) >= 57
    assert np.all(np.diff(rows) > 0)
    chosen = set(frames[rows].tolist())
    # every anchor has its pair frames: most chosen frames pair with another at each offset
    paired = [f for f in chosen if any(f + o in chosen or f - o in chosen for o in OFFSETS)]
    assert len(paired) == len(chosen)
    # spread over the whole clip, not its start
    assert frames[rows].min() == 0 and frames[rows].max() >= 600 - 1 - max(OFFSETS) - 1


def test_frames_with_gaps_take_only_existing_frames():
    frames = np.r_[np.arange(0, 300), np.arange(400, 700)]  # a gap of 100 frames
    rows = calibration_rows(frames, 30, OFFSETS)
    assert set(frames[rows]) <= set(frames.tolist())
    assert len(rows) <= 30


def test_subset_keeps_poses_and_lenses_with_their_frames():
    lens = [ColmapLens("PINHOLE", 10, 10, np.array([float(i), 1.0, 5.0, 5.0])) for i in range(5)]
    T = np.stack([np.eye(4)] * 5)
    T[:, 0, 3] = np.arange(5)
    device = EgoDevice("aria01", np.arange(10, 15), {"rgb": T}, {"rgb": lens})
    sub = device.subset([1, 3])
    assert sub.frames.tolist() == [11, 13]
    assert sub.T_vio_cam["rgb"][:, 0, 3].tolist() == [1.0, 3.0]
    assert [float(lens.params[0]) for lens in sub.lenses["rgb"]] == [1.0, 3.0]


def test_a_negative_budget_is_refused_by_name():
    with pytest.raises(CameraPosesError, match="calibration_max_frames_per_device"):
        check_settings(CameraPosesSettings(calibration_max_frames_per_device=-1))
