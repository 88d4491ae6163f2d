"""Ego-view tracking, the paper's Table 1 on synthetic clips: SORT, ByteTrack, SimpleBaseline, the
ground-contact baseline, EgoFormer; without and with camera-motion compensation for every tracker.

    .venv/bin/python benchmarks/tracking.py [--root build/tracking_bench] [--clips 2] [--frames 150]
        [--people 4] [--scene tagging] [--train-seeds 100] [--train-frames 100] [--epochs 40]
        [--fusion sum] [--no-egoformer] [--depth-onnx FILE --depth-size 384 384] [--no-ablation]

Clips: ``eh_core.synth.synthesize`` test clips (``--clips`` of them, seeds 101, 102, ...) in the
scene with the fastest motion (tagging: runners up to 4.2 m/s, wearers' look-around head turns of
270-330 deg/s, docs/synth.md), 4 exo cameras (the minimum: exo views are not used here), the
``sample`` size (256 x 256 Aria RGB), cached under ``--root`` (a clip is made once per argument set).
Every tracker gets the same simulated detections (``estimates/detections.parquet``) and the same
ByteTrack settings. Camera poses and the ground plane come from the clip's ground truth
(``camera_poses_from_ground_truth``): the benchmark is about tracking, not calibration.

Table 1 is printed twice: without camera-motion compensation (no tracker sees the camera poses,
the paper's setting) and with it for every tracker (``EgoTrackingConfig(ego_motion=True)``: SORT
and ByteTrack move their predicted boxes by the camera's rotation, the 3D-aided runs also
re-anchor on their roots). Rows: SimpleBaseline (the paper's: the mean monocular depth inside the
box; only with ``--depth-onnx``, a depth model the user supplies: none ships here), the
ground-contact baseline (our weight-free root), EgoFormer.

The 3D cost's weight and distance scale are chosen on the first train clip with the ground-contact
baseline, over a 3 x 3 grid, and used for every 3D tracker (``--no-tune``: keep
``EgoTrackingConfig``'s). The ablations (``--no-ablation`` skips them) repeat the comparison
without a box motion model (``StaticBox``) and vary the 3D trackers' box prediction under
compensation (KF-2D alone, rotation compensation only, re-anchoring only).

EgoFormer: a ``tiny_config`` model (``--fusion``: the paper's ``sum``, or ``concat``) trained
(``--epochs``) on the annotations of the train clips (``--train-seeds``: a corpus of synthetic
clips, each cached under ``--root``), made by the pipeline's own assets (clip_manifest ->
cylinders -> boxes_2d -> poses_2d -> poses_3d -> poses_3d_refined, run with
``dagster.materialize``; no meshes, so no body targets), as the paper trains it on its annotation
pipeline's output. ``--no-egoformer`` leaves the row out.

Speed: tracker frames per CPU second (``time.process_time``, the tracker alone, one thread) and
root-estimator instances per CPU second, both on a shared machine (upper bounds on time).
"""

from __future__ import annotations

import single_thread  # noqa: F401  (first: one BLAS thread, set before numpy loads)

import argparse
import dataclasses
import json
import time
from pathlib import Path

from eh_core.camera_poses import camera_poses_from_ground_truth
from eh_core.capture import read_manifest
from eh_core.capture.estimates import read_detections
from eh_core.tracking.ego import (
    EgoTrackingConfig,
    TrackingBenchmark,
    benchmark_markdown,
    evaluate_ego_tracks,
    track_clip,
)
from eh_core.tracking.roots import GroundContactRootEstimator, MonocularDepthRootEstimator, OnnxDepthModel


def cached_clip(root: Path, scene: str, seed: int, frames: int, people: int, split: str) -> Path:
    """A synthetic clip under ``root``, made once per argument set (a stamp file says which)."""
    from eh_core.synth import synthesize

    folder = root / f"{scene}_s{seed}_{split}_{frames}f_{people}p"
    stamp = folder / "metadata.json"
    if not stamp.is_file():
        start = time.perf_counter()
        synthesize(folder, scene, seed, frames=frames, people=people, exo=4, size="sample", split=split)
        print(f"  synthesized {folder.name} in {time.perf_counter() - start:.0f} s", flush=True)
    return folder


def annotate_train_clip(train_clip: Path, work: Path) -> tuple[dict, str]:
    """(products by name, "cached annotations" | "annotation N s") of ``train_clip``: the pipeline's
    annotation assets materialized once into ``work / "storage"`` (cached there)."""
    import dagster as dg

    from eh_assets.defs.assets._clip_asset import PRODUCT_IO_MANAGER_KEY
    from eh_assets.defs.assets.boxes_2d import boxes_2d
    from eh_assets.defs.assets.cylinders import cylinders
    from eh_assets.defs.assets.manifest import clip_manifest
    from eh_assets.defs.assets.poses_2d import poses_2d
    from eh_assets.defs.assets.poses_3d import poses_3d
    from eh_assets.defs.assets.poses_3d_refined import poses_3d_refined
    from eh_assets.definitions import build_resources
    from eh_assets.defs.io_manager import read_product, write_product
    from eh_assets.defs.partitions import CLIPS, clips_partitions

    key = train_clip.name  # already a partition slug ([a-z0-9_-])
    storage = work / "storage"
    start = time.perf_counter()
    source = dg.AssetSpec("camera_poses", partitions_def=clips_partitions).with_io_manager_key(PRODUCT_IO_MANAGER_KEY)
    write_product(camera_poses_from_ground_truth(train_clip), storage / "camera_poses" / f"{key}.parquet")
    data_root = train_clip.parent  # the clip cache: every clip folder in it is a capture
    cached = (storage / "poses_3d_refined" / f"{key}.parquet").is_file()
    if not cached:
        with dg.instance_for_test() as instance:
            instance.add_dynamic_partitions(CLIPS, [key])
            result = dg.materialize([clip_manifest, source, cylinders, boxes_2d, poses_2d, poses_3d, poses_3d_refined],
                                    instance=instance, partition_key=key,
                                    resources=build_resources(data_root=data_root, storage_root=storage))
            assert result.success
    product = {name: read_product(storage / name / f"{key}.parquet")
               for name in ("clip_manifest", "camera_poses", "boxes_2d", "poses_2d", "poses_3d_refined")}
    return product, "cached annotations" if cached else f"annotation {time.perf_counter() - start:.0f} s"


def train_dataset(train_clips: list[Path], config):
    """(ConcatEgoFormerDataset over the train clips' annotations, annotation notes)."""
    from eh_models.annotation_dataset import ConcatEgoFormerDataset, build_annotation_dataset

    parts, notes = [], []
    for clip in train_clips:
        p, note = annotate_train_clip(clip, clip.parent / f".egoformer_{clip.name}")
        parts.append(build_annotation_dataset(clip, p["clip_manifest"], p["camera_poses"], p["boxes_2d"],
                                              p["poses_3d_refined"], p["poses_2d"], None, config))
        notes.append(note)
    return ConcatEgoFormerDataset(parts), notes


def train_egoformer_on(train_clips: list[Path], work: Path, epochs: int, **changes):
    """(EgoFormerRootEstimator, info dict): the tiny EgoFormer (``changes``: config fields, e.g.
    ``fusion``, ``streams``, ``decoders``) trained on the train clips' annotations, or read back from
    ``work / checkpoints`` when a checkpoint of the same config and data is there (its name hashes
    both; training is deterministic, so it is the model a rerun would train)."""
    import torch

    from eh_models.checkpoint import atomic_torch_save, read_checkpoint
    from eh_models.model_product import checkpoint_name, preset_config, train_model_product
    from eh_models.root_estimator import EgoFormerRootEstimator

    torch.set_num_threads(1)
    config = preset_config("tiny", epochs).replace(**changes) if changes else preset_config("tiny", epochs)
    dataset, notes = train_dataset(train_clips, config)
    cached = work / "checkpoints" / checkpoint_name(config, dataset.clips, dataset.fingerprint())
    start = time.perf_counter()
    if cached.is_file():  # the same config and data (the name hashes both): training is deterministic
        estimator = EgoFormerRootEstimator(cached, device="cpu")
        payload = read_checkpoint(cached)
        history, samples = payload["history"], len(dataset)
        parameters = sum(p.numel() for p in estimator.model.parameters())
        train_s, how = float(payload.get("train_s", float("nan"))), "cached checkpoint"
    else:
        model = train_model_product(config, dataset, work / "checkpoints")
        payload = read_checkpoint(model.checkpoint_path)
        payload["train_s"] = train_s = time.perf_counter() - start
        atomic_torch_save(payload, model.checkpoint_path)
        estimator, history, samples, parameters = model.root_estimator(device="cpu"), model.history, model.samples, model.parameters
        how = "trained"
    info = {"samples": samples, "epochs": len(history), "clips": len(train_clips),
            "annotation": ", ".join(sorted(set(notes))) + f", {how}",
            "train_s": train_s, "loss_first": history[0]["loss_total"],
            "loss_last": history[-1]["loss_total"], "parameters": parameters}
    return estimator, info


def tune_3d_weights(clip: Path, w3d_grid: list[float], scale_grid: list[float]) -> tuple[EgoTrackingConfig, list]:
    """The (w3d, distance_scale_m) of the ground-contact baseline with the best IDF1 on ``clip`` (a
    train clip, never a test clip), and the grid's rows."""
    manifest = read_manifest(clip, clip=clip.name)
    poses, detections = camera_poses_from_ground_truth(clip), read_detections(clip)
    grid = []
    for w3d in w3d_grid:
        for scale in scale_grid:
            config = EgoTrackingConfig(w3d=w3d, distance_scale_m=scale)
            tracks = track_clip(clip, manifest, poses, detections, ["ground_contact"],
                                {"ground_contact": GroundContactRootEstimator()}, config)
            (row,) = evaluate_ego_tracks(tracks)
            grid.append((w3d, scale, row["IDF1"], row["IDs"], row["MOTA"]))
    w3d, scale, *_ = max(grid, key=lambda g: (g[2], -g[3]))
    return EgoTrackingConfig(w3d=w3d, distance_scale_m=scale), grid


def run_table(tests: list[Path], trackers: list[str], estimators: dict, config: EgoTrackingConfig) -> list[dict]:
    """Track every test clip with every tracker, print the table, return its rows."""
    tracks = []
    for clip in tests:
        manifest = read_manifest(clip, clip=clip.name)
        start = time.perf_counter()
        tracks.append(track_clip(clip, manifest, camera_poses_from_ground_truth(clip), read_detections(clip),
                                 trackers, estimators, config))
        print(f"  tracked {clip.name} ({len(manifest.ego_devices)} wearers) in {time.perf_counter() - start:.0f} s",
              flush=True)
    rows = evaluate_ego_tracks(tracks)
    print()
    print(benchmark_markdown(TrackingBenchmark.from_rows(rows, [c.name for c in tests])))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", type=Path, default=Path("build/tracking_bench"), help="clip cache folder")
    parser.add_argument("--scene", default="tagging")
    parser.add_argument("--clips", type=int, default=2, help="test clips (seeds 101, 102, ...)")
    parser.add_argument("--frames", type=int, default=150, help="frames per test clip (20 fps)")
    parser.add_argument("--people", type=int, default=4, help="2-4 (each wears Aria glasses)")
    parser.add_argument("--train-seeds", type=int, nargs="+", default=[100],
                        help="seeds of the synthetic train clips (the EgoFormer corpus; the first also tunes w3d)")
    parser.add_argument("--train-frames", type=int, default=100, help="frames of each train clip")
    parser.add_argument("--epochs", type=int, default=40, help="EgoFormer tiny training epochs (~4 min here)")
    parser.add_argument("--fusion", default="sum", choices=["sum", "concat"], help="EgoFormer fusion")
    parser.add_argument("--no-egoformer", action="store_true", help="leave the EgoFormer row out")
    parser.add_argument("--depth-onnx", type=Path, help="SimpleBaseline's monocular depth model (ONNX; none ships)")
    parser.add_argument("--depth-size", type=int, nargs=2, default=[384, 384], metavar=("W", "H"),
                        help="the depth network's input size")
    parser.add_argument("--no-tune", action="store_true",
                        help="keep EgoTrackingConfig's w3d / distance scale instead of choosing them on the train clip")
    parser.add_argument("--no-ablation", action="store_true",
                        help="skip the ablation tables (no box motion model; the 3D trackers' box prediction)")
    parser.add_argument("--json", type=Path, help="also write the rows here")
    args = parser.parse_args()
    args.root.mkdir(parents=True, exist_ok=True)

    print(f"Clips: {args.clips} x {args.frames} frames, {args.people} people, scene {args.scene}, under {args.root}",
          flush=True)
    tests = [cached_clip(args.root, args.scene, 101 + i, args.frames, args.people, "test") for i in range(args.clips)]
    estimators: dict = {"ground_contact": GroundContactRootEstimator()}
    trackers = ["sort", "bytetrack"]
    if args.depth_onnx is not None:
        estimators["simple_baseline"] = MonocularDepthRootEstimator(OnnxDepthModel(args.depth_onnx, tuple(args.depth_size)))
        trackers.append("simple_baseline")
    else:
        print("SimpleBaseline row left out: it needs a monocular depth model (--depth-onnx; none ships here).")
    trackers.append("ground_contact")
    note = ""
    config = EgoTrackingConfig()
    if not (args.no_egoformer and args.no_tune):
        train = [cached_clip(args.root, args.scene, seed, args.train_frames, args.people, "train")
                 for seed in args.train_seeds]
    if not args.no_tune:
        config, grid = tune_3d_weights(train[0], [0.5, 1.0, 2.0], [1.0, 2.0, 3.0])
        print(f"3D weights chosen on {train[0].name} (ground-contact IDF1; the test clips are not looked at):")
        print("| w3d | distance scale m | IDF1 | IDs | MOTA |\n| ---: | ---: | ---: | ---: | ---: |")
        for w3d, scale, idf1, ids, mota in grid:
            print(f"| {w3d} | {scale} | {100 * idf1:.1f} | {ids} | {100 * mota:.1f} |")
        print(f"-> w3d {config.w3d}, distance_scale_m {config.distance_scale_m}", flush=True)
    if not args.no_egoformer:
        try:
            work = args.root / ".egoformer_models"
            estimators["egoformer"], info = train_egoformer_on(train, work, args.epochs, fusion=args.fusion)
            trackers.append("egoformer")
            note = (f"EgoFormer: tiny config ({info['parameters']:,} parameters, fusion {args.fusion}), "
                    f"{info['epochs']} epochs on {info['samples']} instances of {info['clips']} train clip(s) "
                    f"({info['annotation']}, training {info['train_s']:.0f} s wall; total loss "
                    f"{info['loss_first']:.4f} -> {info['loss_last']:.4f}).")
        except ImportError as exc:  # the EgoFormer half is not installed in this checkout
            note = f"EgoFormer row left out: {exc}"
    print(note or "EgoFormer row left out (--no-egoformer).", flush=True)

    print("\nTable 1 without camera-motion compensation (the paper's setting):")
    rows = run_table(tests, trackers, estimators, config)
    print("\nTable 1 with camera-motion compensation for every tracker:")
    ego = dataclasses.replace(config, ego_motion=True)
    rows += run_table(tests, trackers, estimators, ego)
    if not args.no_ablation:
        static = dataclasses.replace(ego, sort=dataclasses.replace(config.sort, motion="static"),
                                     bytetrack=dataclasses.replace(config.bytetrack, motion="static"))
        print("\nAblation: no box motion model (StaticBox) for every tracker, compensation on, otherwise the same:")
        run_table(tests, trackers, estimators, static)
        for title, reanchor, rotate in (("rotation compensation only", False, True),
                                        ("re-anchoring on the root only", True, False)):
            print(f"\nAblation, box prediction of the 3D trackers under compensation: {title}:")
            variant = dataclasses.replace(ego, bytetrack=dataclasses.replace(
                config.bytetrack, reanchor_on_root=reanchor, rotation_compensation=rotate))
            run_table(tests, [t for t in trackers if t not in ("sort", "bytetrack")], estimators, variant)
    by = {(r["tracker"], r["setting"]): r for r in rows}
    for setting in ("none", "ego_motion"):
        base = by[("bytetrack", setting)]
        print(f"\nAgainst ByteTrack, setting {setting} (goal: IDF1 +10 points, identity switches halved):")
        for name in trackers[2:]:
            r = by[(name, setting)]
            print(f"  {r['name']}: IDF1 {100 * (r['IDF1'] - base['IDF1']):+.1f} points, "
                  f"IDs {r['IDs']} vs {base['IDs']} ({r['IDs'] / max(base['IDs'], 1):.2f}x)")
    if args.json:
        args.json.write_text(json.dumps({"rows": rows, "note": note}, indent=1))


if __name__ == "__main__":
    main()
