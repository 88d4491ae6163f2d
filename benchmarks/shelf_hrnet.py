"""Shelf (Belagiannis et al., CVPR 2014): what the real HRNet predictions of mmpose's excerpt measure.

    .venv/bin/python benchmarks/shelf_hrnet.py [--root ../shared/realdata/shelf_mmpose]

The predictions (``pred_shelf_maskrcnn_hrnet_coco.pkl``, keys ``"<camera>_<frame>"``, frames 0-2)
do not show the people annotated in ``actorsGT.mat`` (docs/poses-3d.md): no camera / frame
re-indexing brings a detection near an annotation in 2D, and the triangulated people stand
0.35 m or more from the annotated actors. So this prints what is measurable:

1. the 2D check: for every (annotated camera, frame), the best (camera, frame) of the
   predictions and its mean distance to the annotated actors (pixels, 12 body joints);
2. the HRNet people, grouped across views and RANSAC-triangulated
   (``eh_core.realdata.shelf_eval.triangulate_people``): views, valid joints, reprojection error;
3. per annotated actor and frame, the nearest HRNet person: MPJPE and PCP (Shelf's rule, COCO-17
   mapped to Shelf-14 as ``shelf_eval`` documents) — against a different moment, so these are
   not an accuracy; the distance says how far apart the two are;
4. the reference: ``actor2D`` triangulated and scored the same way (PCP 100 %);
5. part lengths (m) of the HRNet people seen in all 5 views against those of the annotated
   actors: identity- and time-independent up to body size, so a rough check of the HRNet
   triangulation and of the COCO -> Shelf head construction.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from eh_core.realdata import load_shelf
from eh_core.realdata.shelf_eval import SHELF_PARTS, mpjpe_m, part_lengths, pcp, shelf14_from_coco17, triangulate_people
from eh_core.realdata.skeletons import SHELF14_FROM_COCO17, remap
from eh_core.triangulation import triangulate

DEFAULT_ROOT = Path(__file__).resolve().parents[1].parent / "shared" / "realdata" / "shelf_mmpose"


def annotated_actors(data) -> list[int]:
    return [a for a in range(data.actor3d.shape[0]) if np.isfinite(data.actor3d[a]).all()]


def best_2d_matches(data) -> list[tuple[int, int, int, int, float, float]]:
    """(camera, frame, best camera, best frame, its px, the same camera and frame's px): mean over
    annotated actors of the closest detection's mean distance over the 12 body joints."""
    C, _, F = data.actor2d.shape[:3]
    body = SHELF14_FROM_COCO17 >= 0
    actors = annotated_actors(data)

    def distance(c, f, c2, f2):
        dets = remap(data.hrnet[c2, f2][..., :2], SHELF14_FROM_COCO17)[:, body]
        return float(np.mean([np.linalg.norm(dets - data.actor2d[c, a, f][body], axis=2).mean(1).min()
                              for a in actors]))

    rows = []
    for c in range(C):
        for f in range(F):
            scores = {(c2, f2): distance(c, f, c2, f2) for c2 in range(C) for f2 in range(F)}
            (c2, f2), best = min(scores.items(), key=lambda item: item[1])
            rows.append((c, f, c2, f2, best, scores[c, f]))
    return rows


def hrnet_people(data) -> dict[int, list]:
    """{frame: MultiViewPerson list}."""
    frames = sorted({f for _, f in data.hrnet})
    return {f: triangulate_people([data.hrnet[c, f] for c in range(len(data.cameras))], data.cameras) for f in frames}


def nearest_person(people, truth14):
    """(index, Shelf-14 joints, MPJPE m) of the person nearest ``truth14`` (14, 3)."""
    joints = [shelf14_from_coco17(p.joints) for p in people]
    errors = [float(mpjpe_m(j, truth14)) for j in joints]
    i = int(np.nanargmin(errors))
    return i, joints[i], errors[i]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", type=Path, default=DEFAULT_ROOT)
    args = parser.parse_args()
    data = load_shelf(args.root)
    actors = annotated_actors(data)

    print("1. 2D: closest HRNet detections to the annotated actors (mean px over 12 body joints)")
    print("| camera | frame | best camera | best frame | px | same camera, frame px |\n| ---: | ---: | ---: | ---: | ---: | ---: |")
    rows = best_2d_matches(data)
    for c, f, c2, f2, best, same in rows:
        print(f"| {c} | {f} | {c2} | {f2} | {best:.0f} | {same:.0f} |")
    print(f"closest over all: {min(r[4] for r in rows):.0f} px\n")

    people = hrnet_people(data)
    print("2. HRNet people, grouped across the 5 views and triangulated")
    print("| frame | person | views grouped | valid joints | inlier views / joint | reprojection px | pelvis x, y m |")
    print("| ---: | ---: | --- | ---: | ---: | ---: | --- |")
    for f, persons in people.items():
        for i, p in enumerate(persons):
            pelvis = np.nanmean(p.joints[11:13], axis=0)
            print(f"| {f} | {i} | {sorted(p.detections)} | {int(p.valid.sum())} | "
                  f"{p.num_inlier_views[p.valid].mean():.1f} | {np.nanmean(p.reprojection_error_px):.1f} | "
                  f"{pelvis[0]:.2f}, {pelvis[1]:.2f} |")

    print("\n3. Nearest HRNet person to each annotated actor (another moment: not an accuracy)")
    print("| actor | frame | nearest person | MPJPE m | PCP % | pelvis distance m |\n| ---: | ---: | ---: | ---: | ---: | ---: |")
    for a in actors:
        for f, persons in people.items():
            i, joints, error = nearest_person(persons, data.actor3d[a, f])
            hips = slice(2, 4)  # Shelf's right and left hip
            pelvis = np.linalg.norm(joints[hips].mean(0) - data.actor3d[a, f, hips].mean(0))
            print(f"| {a} | {f} | {i} | {error:.2f} | {100 * pcp(joints, data.actor3d[a, f]).mean():.0f} | {pelvis:.2f} |")

    print("\n4. Reference: actor2D triangulated (5 views), the same scoring")
    C = len(data.cameras)
    result = triangulate(data.actor2d.reshape(C, -1, 2), data.cameras)
    points = result.points3d.reshape(data.actor3d.shape)
    for a in actors:
        correct = pcp(points[a], data.actor3d[a])
        print(f"actor {a}: PCP {100 * correct.mean():.0f} % over {correct.size} parts "
              f"({', '.join(SHELF_PARTS)}), MPJPE {1000 * np.nanmean(mpjpe_m(points[a], data.actor3d[a])):.2f} mm")

    print("\n5. Part lengths, m: HRNet people in all 5 views (mean, n) against the annotated actors (mean)")
    hrnet = np.array([part_lengths(shelf14_from_coco17(p.joints)) for persons in people.values()
                      for p in persons if len(p.detections) == C])
    truth = np.array([part_lengths(data.actor3d[a, f]) for a in actors for f in range(data.actor3d.shape[1])])
    print("| part | HRNet | annotated | difference |\n| --- | ---: | ---: | ---: |")
    for k, name in enumerate(SHELF_PARTS):
        h, t = np.nanmean(hrnet[:, k]), truth[:, k].mean()
        print(f"| {name} | {h:.3f} | {t:.3f} | {h - t:+.3f} |")
    print(f"({len(hrnet)} HRNet person-frames, {len(truth)} annotated actor-frames)")


if __name__ == "__main__":
    main()
