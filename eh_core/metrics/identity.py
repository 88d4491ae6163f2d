"""Identity metrics IDF1, IDP, IDR (Ristani et al., ECCV-W 2016), as TrackEval computes them.

Each gt id is assigned to at most one tracker id, once for the whole sequence, so as to
maximise IDTP: the frames in which the pair overlaps at IoU >= 0.5. TrackEval solves this as a
(G+K) x (G+K) min-cost assignment of IDFN + IDFP; since ``IDFN = GT - IDTP`` and
``IDFP = DETS - IDTP``, the same optimum is the max-weight G x K assignment of the overlap
counts, which is what is solved here (smaller, same integers).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.optimize import linear_sum_assignment

from eh_core.metrics.mot_data import MotEvalFrames

MATCH_IOU = 0.5


@dataclasses.dataclass(frozen=True)
class IdentityCounts:
    """Additive identity counts of one or more sequences."""

    idtp: int = 0
    idfn: int = 0
    idfp: int = 0

    def __add__(self, other: "IdentityCounts") -> "IdentityCounts":
        return IdentityCounts(self.idtp + other.idtp, self.idfn + other.idfn, self.idfp + other.idfp)

    def summary(self) -> dict[str, float]:
        """IDF1, IDR, IDP (fractions) and IDTP, IDFN, IDFP."""
        return {
            "IDF1": self.idtp / max(1.0, self.idtp + 0.5 * self.idfp + 0.5 * self.idfn),
            "IDR": self.idtp / max(1.0, self.idtp + self.idfn),
            "IDP": self.idtp / max(1.0, self.idtp + self.idfp),
            "IDTP": self.idtp,
            "IDFN": self.idfn,
            "IDFP": self.idfp,
        }


def identity_counts(data: MotEvalFrames) -> IdentityCounts:
    """Identity counts of one prepared sequence."""
    gt_dets, pred_dets = data.num_gt_dets, data.num_pred_dets
    if pred_dets == 0 or gt_dets == 0:
        return IdentityCounts(0, gt_dets, pred_dets)
    overlap = np.zeros((data.num_gt_ids, data.num_pred_ids), dtype=np.int64)
    for g, k, sim in zip(data.gt_ids, data.pred_ids, data.similarity):
        rows, cols = np.nonzero(sim >= MATCH_IOU)
        overlap[g[rows], k[cols]] += 1  # ids are unique within a frame: no repeated pairs
    rows, cols = linear_sum_assignment(overlap, maximize=True)
    idtp = int(overlap[rows, cols].sum())
    return IdentityCounts(idtp, gt_dets - idtp, pred_dets - idtp)
