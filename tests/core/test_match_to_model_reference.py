"""match_to_model against the code it replaced (benchmarks/match_to_model.py ``reference``: the
distance matrix as one expression): identical matches, ties included (integer descriptors make
exact ties common)."""

import numpy as np

import sys
from pathlib import Path

from eh_core.calibration.colmap_db import FrameFeatures
from eh_core.calibration.localization import ModelDescriptors, match_to_model

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
from match_to_model import reference  # noqa: E402  (the formulation it replaced)


def test_identical_to_the_reference_with_ties():
    rng = np.random.default_rng(3)
    n_points = 300
    point_index = np.r_[np.arange(n_points), rng.integers(0, n_points, 700)]  # 1-9 observations per point
    rng.shuffle(point_index)
    centres = rng.integers(0, 6, (n_points, 128)).astype(np.float32)
    descriptors = centres[point_index] + rng.integers(0, 2, (len(point_index), 128))
    model = ModelDescriptors(xyz=rng.normal(size=(n_points, 3)), point_ids=np.arange(n_points),
                             descriptors=descriptors.astype(np.float32), point_index=point_index)
    q_idx = rng.integers(0, n_points, 2500)
    query = FrameFeatures(rng.uniform(0, 256, (2500, 2)),
                          (centres[q_idx] + rng.integers(0, 2, (2500, 128))).astype(np.float32))
    got, want = match_to_model(query, model, chunk=700), reference(query, model, chunk=700)
    assert len(want[2]) > 50  # enough matches to compare
    for a, b in zip(got, want):
        np.testing.assert_array_equal(a, b)
