"""Evaluate MOTChallenge tracker output: HOTA, CLEAR and Identity metrics in one record.

Why not the ``trackeval`` package itself: trackeval 1.3.0 (PyPI) works with numpy 2, but it
declares ``opencv-python`` (and pycocotools, matplotlib) as hard dependencies. Installing it
puts ``opencv-python`` beside our ``opencv-python-headless``: two distributions writing the
same ``cv2`` package, which OpenCV's packaging says never to do (the GUI build needs libGL and
whichever is installed last wins). So the three metrics are re-implemented here (small
numpy/scipy modules, same preprocessing and float operations), and ``tests/test_metrics.py``
pins them to TrackEval's own output, ``../shared/realdata/mot17/tracker/pedestrian_detailed.csv``,
on three MOT17 sequences to 1e-4 (in practice to ~1e-15).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable
from pathlib import Path

from eh_core.capture.errors import CaptureFormatError
from eh_core.metrics.clear import ClearCounts, clear_counts
from eh_core.metrics.hota import HotaCounts, hota_counts
from eh_core.metrics.identity import IdentityCounts, identity_counts
from eh_core.metrics.mot_data import prepare_mot_sequence
from eh_core.realdata.mot17 import MotSequence, read_mot_file, read_seqinfo

SUMMARY_KEYS = ("HOTA", "DetA", "AssA", "MOTA", "MOTP", "IDF1", "IDP", "IDR", "IDSW", "FP", "FN")
"""What ``eh eval mot`` prints, in this order (ratios as fractions in [0, 1])."""

TRACKEVAL_COLUMNS = {
    **{k: f"{k}___AUC" for k in ("HOTA", "DetA", "AssA", "DetRe", "DetPr", "AssRe", "AssPr", "LocA")},
    **{k: k for k in ("MOTA", "MOTP", "MODA", "CLR_Re", "CLR_Pr", "MTR", "PTR", "MLR", "IDSW", "MT", "PT", "ML",
                      "Frag", "IDF1", "IDR", "IDP", "IDTP", "IDFN", "IDFP", "Dets", "GT_Dets", "IDs", "GT_IDs")},
    "TP": "CLR_TP", "FN": "CLR_FN", "FP": "CLR_FP",
}
"""Our summary names -> the column names of TrackEval's ``pedestrian_detailed.csv``."""


@dataclasses.dataclass(frozen=True)
class MotMetrics:
    """Metrics of one sequence, or of several combined with ``+`` (TrackEval's COMBINED row)."""

    hota: HotaCounts
    clear: ClearCounts
    identity: IdentityCounts
    num_gt_dets: int
    num_pred_dets: int
    num_gt_ids: int
    num_pred_ids: int

    def __add__(self, other: "MotMetrics") -> "MotMetrics":
        return MotMetrics(*(getattr(self, f.name) + getattr(other, f.name) for f in dataclasses.fields(self)))

    def summary(self) -> dict[str, float]:
        """Every metric by name (see :data:`TRACKEVAL_COLUMNS`); HOTA family averaged over alpha."""
        out: dict[str, float] = {}
        out.update(self.hota.summary())
        out.update(self.clear.summary())
        out.update(self.identity.summary())
        out.update(Dets=self.num_pred_dets, GT_Dets=self.num_gt_dets, IDs=self.num_pred_ids, GT_IDs=self.num_gt_ids)
        return out


def evaluate_mot(gt: MotSequence, pred: MotSequence, num_frames: int | None = None) -> MotMetrics:
    """HOTA, CLEAR and Identity of tracker output ``pred`` against ground truth ``gt``
    (MOTChallenge 2D boxes, pedestrians; see :mod:`eh_core.metrics.mot_data`)."""
    data = prepare_mot_sequence(gt, pred, num_frames)
    return MotMetrics(
        hota=hota_counts(data),
        clear=clear_counts(data),
        identity=identity_counts(data),
        num_gt_dets=data.num_gt_dets,
        num_pred_dets=data.num_pred_dets,
        num_gt_ids=data.num_gt_ids,
        num_pred_ids=data.num_pred_ids,
    )


def find_seqinfo(gt_path: str | Path) -> Path | None:
    """``SEQ/seqinfo.ini`` for a MOTChallenge ``SEQ/gt/gt.txt``, when it exists."""
    candidate = Path(gt_path).resolve().parent.parent / "seqinfo.ini"
    return candidate if candidate.is_file() else None


def evaluate_mot_files(
    gt_path: str | Path, pred_path: str | Path, seqinfo_path: str | Path | None = None
) -> MotMetrics:
    """:func:`evaluate_mot` on files: ``gt_path`` a 9-column MOT ground truth, ``pred_path`` a
    10-column tracker result. The sequence length comes from ``seqinfo_path`` (default: the
    ``seqinfo.ini`` of the MOTChallenge layout, when present; else the last frame seen).
    Errors name the offending file."""
    gt = read_mot_file(gt_path, kind="gt")
    pred = read_mot_file(pred_path, kind="result")
    seqinfo_path = seqinfo_path if seqinfo_path is not None else find_seqinfo(gt_path)
    num_frames = read_seqinfo(seqinfo_path)["seqLength"] if seqinfo_path is not None else None
    for path, seq in ((gt_path, gt), (pred_path, pred)):
        if num_frames is not None and seq.num_rows and int(seq.frames.max()) > num_frames:
            raise CaptureFormatError(
                path, f"frame {int(seq.frames.max())} is beyond seqLength {num_frames} of {seqinfo_path}"
            )
    try:
        return evaluate_mot(gt, pred, num_frames)
    except ValueError as exc:
        text = str(exc)
        path = gt_path if text.startswith("ground truth") else pred_path
        raise CaptureFormatError(path, text) from None


def combine(metrics: Iterable[MotMetrics]) -> MotMetrics:
    """Sum of several sequences' metrics (at least one)."""
    items = list(metrics)
    if not items:
        raise ValueError("combine: no sequences given")
    total = items[0]
    for m in items[1:]:
        total = total + m
    return total
