"""EgoFormer ablations, the paper's Table 4: input streams (RGB only; RGB + SLAM; + box; + instance,
the full model) and each decoder removed (no mesh, no 2D pose), plus our concat fusion; each
variant trained and scored by tracking.

    .venv/bin/python benchmarks/egoformer_ablation.py [--root build/tracking_bench] [--clips 1]
        [--frames 150] [--train-seeds 100] [--epochs 40] [--variants full rgb ...] [--json FILE]

Every variant is the ``tiny_config`` model (2 blocks, D 64, 2 heads, 64 x 48 input; ``--epochs``)
with ``EgoFormerSettings.streams`` / ``decoders`` / ``fusion`` changed, trained with the same seed
on the annotations of the synthetic train clips (``benchmarks/tracking.py``'s ``train_egoformer_on``:
the pipeline's own annotation assets; no meshes, so the mesh head has no targets there and
"no mesh" only drops its parameters; checkpoints cached under ``--root/.egoformer_models``), then used as the root estimator of the 3D-aided ByteTrack on
the synthetic test clips (seeds 101, ...), scored as Table 1 in the paper's setting (no
camera-motion compensation, ``EgoTrackingConfig()``'s 3D weights). The stream ablation sums only
the listed features into F; the pose head always reads F_instance (docs/egoformer.md).
"""

from __future__ import annotations

import single_thread  # noqa: F401  (first: one BLAS thread, set before numpy loads)

import argparse
import json
import time
from pathlib import Path

from tracking import cached_clip, train_egoformer_on

from eh_core.camera_poses import camera_poses_from_ground_truth
from eh_core.capture import read_manifest
from eh_core.capture.estimates import read_detections
from eh_core.tracking.ego import EgoTrackingConfig, evaluate_ego_tracks, track_clip

ALL_STREAMS = ("rgb", "left", "right", "bbox", "instance")
VARIANTS = {
    "rgb": ("RGB only", {"streams": ("rgb",)}),
    "rgb_slam": ("RGB + SLAM", {"streams": ("rgb", "left", "right")}),
    "rgb_slam_box": ("RGB + SLAM + box", {"streams": ("rgb", "left", "right", "bbox")}),
    "full": ("+ instance (full, sum fusion)", {}),
    "no_mesh": ("full, no mesh decoder", {"decoders": ("bev", "pose")}),
    "no_pose": ("full, no 2D pose decoder", {"decoders": ("bev", "mesh")}),
    "concat": ("full, concat fusion (ours)", {"fusion": "concat"}),
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", type=Path, default=Path("build/tracking_bench"), help="clip cache folder")
    parser.add_argument("--scene", default="tagging")
    parser.add_argument("--clips", type=int, default=1, help="test clips (seeds 101, ...)")
    parser.add_argument("--frames", type=int, default=150)
    parser.add_argument("--people", type=int, default=4)
    parser.add_argument("--train-seeds", type=int, nargs="+", default=[100])
    parser.add_argument("--train-frames", type=int, default=100)
    parser.add_argument("--epochs", type=int, default=12, help="tiny_config's own 12 (the asset trains 40)")
    parser.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    parser.add_argument("--json", type=Path, help="also write the rows here")
    args = parser.parse_args()
    tests = [cached_clip(args.root, args.scene, 101 + i, args.frames, args.people, "test") for i in range(args.clips)]
    train = [cached_clip(args.root, args.scene, s, args.train_frames, args.people, "train") for s in args.train_seeds]
    config = EgoTrackingConfig()  # the paper's setting: no camera-motion compensation
    rows = []
    for key in args.variants:
        title, changes = VARIANTS[key]
        start = time.perf_counter()
        estimator, info = train_egoformer_on(train, args.root / ".egoformer_models", args.epochs, **changes)
        tracks = [track_clip(c, read_manifest(c, clip=c.name), camera_poses_from_ground_truth(c), read_detections(c),
                             ["egoformer"], {"egoformer": estimator}, config) for c in tests]
        (r,) = evaluate_ego_tracks(tracks)
        row = {"variant": key, "title": title, **{k: r[k] for k in ("IDF1", "MOTA", "IDs", "HOTA", "FP", "FN")},
               "samples": info["samples"], "parameters": info["parameters"], "train_s": info["train_s"],
               "loss_last": info["loss_last"]}
        rows.append(row)
        print(f"  {key}: IDF1 {100 * r['IDF1']:.1f}, {time.perf_counter() - start:.0f} s ({info['annotation']})", flush=True)
    print(f"\nTable 4 (tiny config, {args.epochs} epochs, {rows[0]['samples']} train instances of "
          f"{len(train)} clip(s); tracked on {len(tests)} test clip(s) x {args.frames} frames, no compensation):\n")
    print("| variant | params | IDF1 | MOTA | IDs | HOTA | FP | FN | final loss | train s |")
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    for r in rows:
        print(f"| {r['title']} | {r['parameters']:,} | {100 * r['IDF1']:.1f} | {100 * r['MOTA']:.1f} | {r['IDs']} "
              f"| {100 * r['HOTA']:.1f} | {r['FP']} | {r['FN']} | {r['loss_last']:.4f} | {r['train_s']:.0f} |")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
