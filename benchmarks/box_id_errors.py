"""Where a clip's box identities go wrong: every ground-truth / estimate pair of
``eh eval annotation``'s matching whose person ids differ (docs/boxes.md).

    .venv/bin/python benchmarks/box_id_errors.py CLIP_DIR [--storage-root ROOT]

Prints the pair count, the wrong pairs per view, then one row per wrong pair: view, frame, the gt
person, the estimate's person, the pair's IoU, the largest IoU of that gt box with another
person's gt box in the same image (how much the two overlap), and whether a detection refined
the estimate.
"""

from __future__ import annotations

import argparse
from collections import Counter
from pathlib import Path

import numpy as np

from eh_assets.defs.io_manager import read_product
from eh_core.boxes import Boxes2D
from eh_core.evaluation.boxes import ground_truth_boxes, matched_pairs


def box_iou(a: np.ndarray, b: np.ndarray) -> float:
    """IoU of two (4,) x1 y1 x2 y2 boxes."""
    w = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    h = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - w * h
    return float(w * h / union) if union > 0 else 0.0


def wrong_pairs(boxes: Boxes2D, clip: Path) -> tuple[int, list[tuple]]:
    """(pairs, [(view, frame, gt person, estimated person, IoU, overlap with another gt box, refined)])
    of the evaluation's own matching (``eh_core.evaluation.boxes.matched_pairs``)."""
    truth = ground_truth_boxes(clip)
    t_view, t_frame, t_person = (np.asarray(a) for a in truth[:3])
    t_box = np.asarray(truth[3], dtype=np.float64).reshape(-1, 4)
    est, gt_rows, est_rows, ious = matched_pairs(boxes, truth)
    wrong = []
    for g, e, iou in zip(gt_rows, est_rows, ious):
        if t_person[g] == est.person[e]:
            continue
        same_image = np.flatnonzero((t_view == t_view[g]) & (t_frame == t_frame[g]) & np.all(np.isfinite(t_box), axis=1))
        overlap = max((box_iou(t_box[g], t_box[o]) for o in same_image if o != g), default=0.0)
        wrong.append((str(t_view[g]), int(t_frame[g]), int(t_person[g]), int(est.person[e]), float(iou), overlap,
                      bool(est.matched[e])))
    return len(gt_rows), sorted(wrong)  # by view, then frame


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("clip", type=Path)
    parser.add_argument("--storage-root", type=Path, default=Path(".dagster/storage"))
    args = parser.parse_args()
    boxes = read_product(args.storage_root / "boxes_2d" / f"{args.clip.name}.parquet", Boxes2D)
    pairs, wrong = wrong_pairs(boxes, args.clip)
    print(f"pairs {pairs}, wrong ids {len(wrong)} (id accuracy {1 - len(wrong) / max(pairs, 1):.4f})")
    print("per view:", ", ".join(f"{v} {n}" for v, n in Counter(w[0] for w in wrong).most_common()))
    print("| view | frame | gt person | estimated | IoU | gt overlap | refined |")
    print("| --- | ---: | ---: | ---: | ---: | ---: | --- |")
    for view, frame, person, estimated, iou, overlap, refined in wrong:
        print(f"| {view} | {frame} | {person} | {estimated} | {iou:.2f} | {overlap:.2f} | {refined} |")


if __name__ == "__main__":
    main()
