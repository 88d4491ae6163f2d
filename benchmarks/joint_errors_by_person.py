"""Where a clip's 3D joint error comes from: per person, the MPJPE of the raw 3D poses, the refined
3D poses and the mesh joints against gt/, and per COCO-17 joint (cm), in gt's world (the camera
poses' rig alignment, as ``eh eval annotation``).

    .venv/bin/python benchmarks/joint_errors_by_person.py CLIP_DIR STORAGE_ROOT [--key KEY]

e.g. ``build/generalization/clips/draw2026/tagging_s8666_exo06_p2_f60_sample build/generalization/storage``
after ``benchmarks/camera_poses.py --clips 10``. A mesh that errs as much as the refined joints it
was fitted to inherits them; one that errs more adds its own.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from eh_assets.defs.io_manager import read_product
from eh_core.evaluation.camera_poses import world_to_ground_truth
from eh_core.evaluation.meshes import joint_errors_m

JOINTS = ("nose", "l_eye", "r_eye", "l_ear", "r_ear", "l_sho", "r_sho", "l_elb", "r_elb", "l_wri", "r_wri",
          "l_hip", "r_hip", "l_knee", "r_knee", "l_ank", "r_ank")


def stage_errors(clip: Path, storage: Path, key: str) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """stage -> (person (N,), errors (N, 17) m) of its finite rows."""
    S = world_to_ground_truth(read_product(storage / "camera_poses" / f"{key}.parquet"), clip)
    out = {}
    for stage in ("poses_3d", "poses_3d_refined", "meshes"):
        product = read_product(storage / stage / f"{key}.parquet")
        joints = np.asarray(product.joints, dtype=np.float64)
        keep = np.isfinite(joints).all(axis=(1, 2))
        if stage == "meshes":
            keep &= np.asarray(product.valid, bool)
        world = S.apply(joints[keep].reshape(-1, 3)).reshape(-1, 17, 3)
        out[stage] = (product.person[keep], joint_errors_m(world, product.person[keep], product.frame[keep], clip))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("clip", type=Path)
    parser.add_argument("storage", type=Path)
    parser.add_argument("--key", default=None, help="partition key (default: the clip folder's name)")
    args = parser.parse_args()
    key = args.key or args.clip.name
    print("| stage | person | rows | MPJPE cm | " + " | ".join(JOINTS) + " |")
    print("|---|---:|---:|---:|" + "---:|" * len(JOINTS))
    for stage, (person, errors) in stage_errors(args.clip, args.storage, key).items():
        for p in np.unique(person):
            e = errors[person == p]
            cells = " | ".join(f"{v * 100:.1f}" for v in np.nanmean(e, axis=0))
            print(f"| {stage} | {int(p)} | {len(e)} | {np.nanmean(e) * 100:.2f} | {cells} |")


if __name__ == "__main__":
    main()
