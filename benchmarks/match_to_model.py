"""match_to_model (ego-frame localization's descriptor matching) against the code it replaced
(``reference``: the distance matrix as one expression, three full-size temporaries): CPU time per
frame on one thread, and whether the matches are identical.

    .venv/bin/python benchmarks/match_to_model.py [--keypoints 1500 --descriptors 10600 --frames 20]

Random SIFT-like descriptors (uint8 scale) at the sizes of tagging_s01's localization (10.6k model
descriptors, ~1.5k keypoints per 256 px RGB frame).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from threadpoolctl import threadpool_limits

from eh_core.calibration.colmap_db import FrameFeatures
from eh_core.calibration.localization import ModelDescriptors, match_to_model


def reference(features, model, ratio=0.8, chunk=1024):
    query_desc = np.asarray(features.descriptors, dtype=np.float32)
    order = np.argsort(model.point_index, kind="stable")
    train = np.asarray(model.descriptors, dtype=np.float32)[order]
    point_of = model.point_index[order]
    points, starts, counts = np.unique(point_of, return_index=True, return_counts=True)
    first_of = np.empty(points.max() + 1, dtype=np.int64)
    count_of = np.zeros(points.max() + 1, dtype=np.int64)
    first_of[points], count_of[points] = starts, counts
    train_sq = np.einsum("ij,ij->i", train, train)
    best_point, best_d2, second_d2 = [], [], []
    for start in range(0, len(query_desc), chunk):
        q = query_desc[start:start + chunk]
        d2 = np.einsum("ij,ij->i", q, q)[:, None] + train_sq[None, :] - 2.0 * (q @ train.T)
        rows = np.arange(len(q))
        best = np.argmin(d2, axis=1)
        p = point_of[best]
        best_point.append(p)
        best_d2.append(d2[rows, best])
        for j in range(int(counts.max())):
            hit = j < count_of[p]
            d2[rows[hit], first_of[p[hit]] + j] = np.inf
        second_d2.append(d2.min(axis=1))
    best_point, best_d2, second_d2 = map(np.concatenate, (best_point, best_d2, second_d2))
    best_d2 = np.maximum(best_d2, 0.0)
    keep = best_d2 < (ratio * ratio) * second_d2
    query = np.flatnonzero(keep)
    point = best_point[query]
    order = np.lexsort((best_d2[query], point))
    first = order[np.r_[True, point[order][1:] != point[order][:-1]]]
    return features.keypoints[query[first]], model.xyz[point[first]], point[first].astype(np.int64)



def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--keypoints", type=int, default=1500)
    ap.add_argument("--descriptors", type=int, default=10600)
    ap.add_argument("--points", type=int, default=1200)
    ap.add_argument("--frames", type=int, default=20)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    point_index = np.r_[np.arange(args.points), rng.integers(0, args.points, args.descriptors - args.points)]
    centres = rng.integers(0, 120, (args.points, 128)).astype(np.float32)
    model = ModelDescriptors(xyz=rng.normal(size=(args.points, 3)), point_ids=np.arange(args.points),
                             descriptors=centres[point_index] + rng.normal(0, 8, (len(point_index), 128)).astype(np.float32),
                             point_index=point_index)
    frames = []
    for _ in range(args.frames):
        idx = rng.integers(0, args.points, args.keypoints)
        frames.append(FrameFeatures(rng.uniform(0, 256, (args.keypoints, 2)),
                                    (centres[idx] + rng.normal(0, 8, (args.keypoints, 128))).astype(np.float32)))
    with threadpool_limits(1):
        timing = {}
        for name, fn in (("before", reference), ("after (one temporary fewer)", match_to_model)):
            t0 = time.process_time()
            out = [fn(f, model) for f in frames]
            timing[name] = ((time.process_time() - t0) / len(frames), out)
    same = all(all(np.array_equal(a, b) for a, b in zip(x, y))
               for x, y in zip(*(o for _, o in timing.values())))
    print("| version | CPU ms / frame |\n|---|---|")
    for name, (sec, _) in timing.items():
        print(f"| {name} | {sec * 1000:.1f} |")
    print(f"identical matches: {same}")


if __name__ == "__main__":
    main()
