"""CLEAR MOT metrics (Bernardin & Stiefelhagen 2008; MT/ML from Li et al. 2009), as TrackEval.

Per frame, ground truth and tracker boxes are matched at IoU >= 0.5 by a Hungarian assignment
that first keeps the match each gt id had in the previous frame and then maximises IoU. An id
switch is a gt id matched to a different tracker id than at its last match (any number of
frames back). ``MOTA = 1 - (FN + FP + IDSW) / GT``, ``MOTP`` = mean IoU of the matches; a gt
id is mostly tracked (MT) when matched in > 80 % of its frames, mostly lost (ML) below 20 %.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.optimize import linear_sum_assignment

from eh_core.metrics.mot_data import MotEvalFrames

MATCH_IOU = 0.5
MOSTLY_TRACKED = 0.8
MOSTLY_LOST = 0.2
# A match kept from the previous frame outweighs any IoU gain (IoU <= 1), as in TrackEval.
_CONTINUATION_BONUS = 1000.0
_EPS = np.finfo(float).eps


@dataclasses.dataclass(frozen=True)
class ClearCounts:
    """Additive CLEAR counts of one or more sequences."""

    tp: int = 0
    fn: int = 0
    fp: int = 0
    idsw: int = 0
    motp_sum: float = 0.0
    mt: int = 0
    pt: int = 0
    ml: int = 0
    frag: int = 0
    frames: int = 0

    def __add__(self, other: "ClearCounts") -> "ClearCounts":
        return ClearCounts(*(getattr(self, f.name) + getattr(other, f.name) for f in dataclasses.fields(self)))

    def summary(self) -> dict[str, float]:
        """MOTA, MOTP, MODA, CLR_Re, CLR_Pr, MTR, PTR, MLR (fractions) and the counts."""
        gt = max(1.0, self.tp + self.fn)
        ids = max(1.0, self.mt + self.pt + self.ml)
        return {
            "MOTA": (self.tp - self.fp - self.idsw) / gt,
            "MOTP": self.motp_sum / max(1.0, self.tp),
            "MODA": (self.tp - self.fp) / gt,
            "CLR_Re": self.tp / gt,
            "CLR_Pr": self.tp / max(1.0, self.tp + self.fp),
            "MTR": self.mt / ids,
            "PTR": self.pt / ids,
            "MLR": self.ml / ids,
            "TP": self.tp,
            "FN": self.fn,
            "FP": self.fp,
            "IDSW": self.idsw,
            "MT": self.mt,
            "PT": self.pt,
            "ML": self.ml,
            "Frag": self.frag,
        }


def clear_counts(data: MotEvalFrames) -> ClearCounts:
    """CLEAR counts of one prepared sequence."""
    if data.num_pred_dets == 0:
        return ClearCounts(fn=data.num_gt_dets, ml=data.num_gt_ids, frames=data.num_frames)
    if data.num_gt_dets == 0:
        return ClearCounts(fp=data.num_pred_dets, frames=data.num_frames)
    G = data.num_gt_ids
    present = np.zeros(G)  # frames each gt id is in
    matched = np.zeros(G)  # frames each gt id is matched in
    fragments = np.zeros(G)  # times each gt id's track (re)starts
    last_match = np.full(G, np.nan)  # tracker id at the last match, any frame back (IDSW)
    prev_frame_match = np.full(G, np.nan)  # tracker id in the previous frame only (matching)
    tp = fn = fp = idsw = 0
    motp_sum = 0.0
    for g, k, sim in zip(data.gt_ids, data.pred_ids, data.similarity):
        if len(g) == 0:
            fp += len(k)
            continue
        if len(k) == 0:
            fn += len(g)
            present[g] += 1
            continue
        score = _CONTINUATION_BONUS * (k[None, :] == prev_frame_match[g][:, None]) + sim
        score[sim < MATCH_IOU - _EPS] = 0.0
        rows, cols = linear_sum_assignment(-score)
        ok = score[rows, cols] > _EPS
        rows, cols = rows[ok], cols[ok]
        mg, mk = g[rows], k[cols]
        before = last_match[mg]
        idsw += int(np.sum(~np.isnan(before) & (mk != before)))
        present[g] += 1
        matched[mg] += 1
        was_untracked = np.isnan(prev_frame_match)
        last_match[mg] = mk
        prev_frame_match[:] = np.nan
        prev_frame_match[mg] = mk
        fragments += was_untracked & ~np.isnan(prev_frame_match)
        tp += len(mg)
        fn += len(g) - len(mg)
        fp += len(k) - len(mg)
        motp_sum += float(np.sum(sim[rows, cols]))
    ratio = matched[present > 0] / present[present > 0]
    mt = int(np.sum(ratio > MOSTLY_TRACKED))
    pt = int(np.sum(ratio >= MOSTLY_LOST)) - mt
    return ClearCounts(
        tp=tp, fn=fn, fp=fp, idsw=idsw, motp_sum=motp_sum, mt=mt, pt=pt, ml=G - mt - pt,
        frag=int(np.sum(fragments[fragments > 0] - 1)), frames=data.num_frames,
    )
