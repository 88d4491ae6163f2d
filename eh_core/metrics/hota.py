"""HOTA: Higher Order Tracking Accuracy (Luiten et al., IJCV 2021), as TrackEval computes it.

For each localisation threshold ``alpha`` in 0.05, 0.10, ..., 0.95:
``DetA = TP / (TP + FN + FP)``, ``AssA`` = mean over true positives ``c`` of
``|TPA(c)| / (|TPA(c)| + |FNA(c)| + |FPA(c)|)``, ``HOTA = sqrt(DetA * AssA)``; the reported
value is the mean over the 19 thresholds. Matching per frame maximises IoU weighted by the
global alignment score of each (gt id, tracker id) pair, computed once over the sequence.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.optimize import linear_sum_assignment

from eh_core.metrics.mot_data import MotEvalFrames

ALPHAS = np.arange(0.05, 0.99, 0.05)
"""(A,) = (19,) localisation thresholds; the same floats as TrackEval's ``np.arange``."""
_EPS = np.finfo(float).eps


@dataclasses.dataclass(frozen=True)
class HotaCounts:
    """Additive HOTA sums of one or more sequences; every field is (A,) over :data:`ALPHAS`.

    ``ass_*_sum`` are the numerators of AssA / AssRe / AssPr (sums over true positives), and
    ``loc_sum`` the summed IoU of the true positives, so sequences combine by adding (the
    same as TrackEval's TP-weighted averages).
    """

    tp: np.ndarray
    fn: np.ndarray
    fp: np.ndarray
    ass_a_sum: np.ndarray
    ass_re_sum: np.ndarray
    ass_pr_sum: np.ndarray
    loc_sum: np.ndarray

    def __add__(self, other: "HotaCounts") -> "HotaCounts":
        return HotaCounts(*(getattr(self, f.name) + getattr(other, f.name) for f in dataclasses.fields(self)))

    @classmethod
    def zero(cls) -> "HotaCounts":
        return cls(*(np.zeros(len(ALPHAS)) for _ in dataclasses.fields(cls)))

    def per_alpha(self) -> dict[str, np.ndarray]:
        """HOTA, DetA, AssA, DetRe, DetPr, AssRe, AssPr, LocA, each (A,)."""
        tp1 = np.maximum(1.0, self.tp)
        det_a = self.tp / np.maximum(1.0, self.tp + self.fn + self.fp)
        ass_a = self.ass_a_sum / tp1
        return {
            "HOTA": np.sqrt(det_a * ass_a),
            "DetA": det_a,
            "AssA": ass_a,
            "DetRe": self.tp / np.maximum(1.0, self.tp + self.fn),
            "DetPr": self.tp / np.maximum(1.0, self.tp + self.fp),
            "AssRe": self.ass_re_sum / tp1,
            "AssPr": self.ass_pr_sum / tp1,
            "LocA": np.maximum(1e-10, self.loc_sum) / np.maximum(1e-10, self.tp),
        }

    def summary(self) -> dict[str, float]:
        """Each per-alpha value averaged over the thresholds (TrackEval's ``___AUC`` columns)."""
        return {name: float(np.mean(values)) for name, values in self.per_alpha().items()}


def hota_counts(data: MotEvalFrames) -> HotaCounts:
    """HOTA sums of one prepared sequence."""
    zeros = np.zeros(len(ALPHAS))
    if data.num_pred_dets == 0 or data.num_gt_dets == 0:
        return HotaCounts(zeros, zeros + data.num_gt_dets, zeros + data.num_pred_dets, zeros, zeros, zeros, zeros)
    G, K = data.num_gt_ids, data.num_pred_ids
    # Pass 1: global alignment between ids, each frame's IoU soft-normalised (TrackEval's sim_iou).
    potential = np.zeros((G, K))
    gt_count = np.zeros(G)
    pred_count = np.zeros(K)
    for g, k, sim in zip(data.gt_ids, data.pred_ids, data.similarity):
        denom = sim.sum(0)[None, :] + sim.sum(1)[:, None] - sim
        sim_iou = np.zeros_like(sim)
        ok = denom > _EPS
        sim_iou[ok] = sim[ok] / denom[ok]
        potential[g[:, None], k[None, :]] += sim_iou  # ids are unique within a frame
        gt_count[g] += 1
        pred_count[k] += 1
    alignment = potential / (gt_count[:, None] + pred_count[None, :] - potential)

    # Pass 2: one Hungarian matching per frame; thresholds applied to its matches afterwards.
    match_g, match_k, match_sim = [], [], []
    for g, k, sim in zip(data.gt_ids, data.pred_ids, data.similarity):
        if len(g) == 0 or len(k) == 0:
            continue
        rows, cols = linear_sum_assignment(-(alignment[g[:, None], k[None, :]] * sim))
        match_g.append(g[rows])
        match_k.append(k[cols])
        match_sim.append(sim[rows, cols])
    match_g, match_k, match_sim = (np.concatenate(x) for x in (match_g, match_k, match_sim))

    tp, ass_a, ass_re, ass_pr, loc = (np.zeros(len(ALPHAS)) for _ in range(5))
    for a, alpha in enumerate(ALPHAS):
        ok = match_sim >= alpha - _EPS
        tp[a] = ok.sum()
        loc[a] = match_sim[ok].sum()
        # matches per (gt id, tracker id) pair: a sparse form of TrackEval's dense matches_count
        pairs, n = np.unique(match_g[ok] * K + match_k[ok], return_counts=True)
        gc, pc = gt_count[pairs // K], pred_count[pairs % K]
        ass_a[a] = np.sum(n * n / np.maximum(1.0, gc + pc - n))
        ass_re[a] = np.sum(n * n / np.maximum(1.0, gc))
        ass_pr[a] = np.sum(n * n / np.maximum(1.0, pc))
    return HotaCounts(tp, data.num_gt_dets - tp, data.num_pred_dets - tp, ass_a, ass_re, ass_pr, loc)
