"""The Pose2Sim single-person demo (4 Qualisys-calibrated cameras, real video) through the exo-only
path, side by side with Pose2Sim's own triangulation of the very same 2D keypoints.

    .venv/bin/python benchmarks/pose2sim_demo.py [--frames 100] [--work DIR]
        [--pose2sim-python /work/venvs/pose2sim/bin/python]

1. ``eh import pose2sim`` (``import_pose2sim``) of ``../shared/realdata/pose2sim/Demo_SinglePerson``;
2. Dagster materializes clip_manifest .. meshes on it (shipped BlazePose on the real pixels);
3. poses_2d's keypoints (the confident ones; the others with likelihood 0) are written as the
   OpenPose JSON Pose2Sim reads, with the demo's Config.toml and calibration, and
   ``benchmarks/pose2sim_reference.py`` runs Pose2Sim's qualisys conversion + triangulation in
   its own venv (PyPI ``pose2sim``; never installed in the project's venv);
4. one table: for our poses_3d (RANSAC, inlier threshold 20 px), poses_3d_refined, and
   Pose2Sim's triangulation (camera exclusion until <= 15 px, likelihood >= 0.3), on the 13 joints
   Pose2Sim's COCO_17 skeleton has (no eyes / ears), scored alike (``score``): valid-joint
   fraction, median reprojection error (mean over the inlier views of a joint, our camera
   models), inlier ratio (observed confident views within 15 px / observed confident views),
   bone-length coefficient of variation (median over the 12 limbs of poses.LIMB_JOINTS).
   Also our poses_3d's own figures (inlier threshold 20 px) and the asset times.
"""

from __future__ import annotations

import argparse
import json
import shutil
import warnings
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

DEMO = ROOT.parent / "shared" / "realdata" / "pose2sim" / "Demo_SinglePerson"
ASSETS = ("clip_manifest", "camera_poses", "cylinders", "boxes_2d", "poses_2d", "poses_3d", "poses_3d_refined",
          "meshes")
P2S_JOINTS = {"Nose": 0, "LShoulder": 5, "RShoulder": 6, "LElbow": 7, "RElbow": 8, "LWrist": 9, "RWrist": 10,
              "LHip": 11, "RHip": 12, "LKnee": 13, "RKnee": 14, "LAnkle": 15, "RAnkle": 16}  # Pose2Sim COCO_17
COMMON = sorted(P2S_JOINTS.values())
EVAL_THRESHOLD_PX = 15.0  # Pose2Sim's reproj_error_threshold_triangulation
LIKELIHOOD = 0.3  # Pose2Sim's likelihood_threshold_triangulation


def materialize(capture_root: Path, storage: Path) -> tuple[str, dict]:
    import dagster as dg

    from eh_assets.definitions import build_resources
    from eh_assets.defs.assets.boxes_2d import boxes_2d
    from eh_assets.defs.assets.camera_poses import camera_poses
    from eh_assets.defs.assets.cylinders import cylinders
    from eh_assets.defs.assets.manifest import clip_manifest
    from eh_assets.defs.assets.meshes import meshes
    from eh_assets.defs.assets.poses_2d import poses_2d
    from eh_assets.defs.assets.poses_3d import poses_3d
    from eh_assets.defs.assets.poses_3d_refined import poses_3d_refined
    from eh_assets.defs.partitions import CLIPS
    from eh_core.capture import discover_captures

    (key, _), = discover_captures(capture_root).items()
    seconds = {}
    with dg.instance_for_test() as instance:
        instance.add_dynamic_partitions(CLIPS, [key])
        result = dg.materialize([clip_manifest, camera_poses, cylinders, boxes_2d, poses_2d, poses_3d,
                                 poses_3d_refined, meshes], instance=instance, partition_key=key,
                                run_config={"loggers": {"console": {"config": {"log_level": "WARNING"}}}},
                                resources=build_resources(data_root=capture_root, storage_root=storage))
        for event in result.all_events:
            if event.event_type_value == "STEP_SUCCESS":
                seconds[event.step_key] = event.event_specific_data.duration_ms / 1000
    assert result.success
    return key, seconds


def keypoints_by_view(poses2d, views: list[str], frames: list[int]) -> np.ndarray:
    """(C, T, 17, 3) the kept person-views' keypoints, likelihood 0 where not confident or absent."""
    out = np.zeros((len(views), len(frames), 17, 3))
    col, row = {v: i for i, v in enumerate(views)}, {f: i for i, f in enumerate(frames)}
    for i in np.flatnonzero(poses2d.kept & (poses2d.person == 0)):
        kp = np.nan_to_num(poses2d.keypoints[i].astype(np.float64))
        kp[~poses2d.confident[i], 2] = 0.0
        out[col[str(poses2d.view[i])], row[int(poses2d.frame[i])]] = kp
    return out


def write_openpose(kp: np.ndarray, views: list[str], project: Path) -> None:
    """OpenPose JSON per view and frame (``pose/camNN_json/camNN_%06d.json``, frames from 0)."""
    for c, view in enumerate(views):
        folder = project / "pose" / f"{view}_json"
        folder.mkdir(parents=True)
        for t in range(kp.shape[1]):
            people = [] if not kp[c, t, :, 2].any() else [
                {"person_id": [-1], "pose_keypoints_2d": kp[c, t].reshape(-1).round(3).tolist()}]
            (folder / f"{view}_{t:06d}.json").write_text(json.dumps({"version": 1.3, "people": people}))


def read_trc(path: Path, frames: int) -> np.ndarray:
    """(T, 17, 3) z-up world joints from Pose2Sim's TRC (Y-up columns: y, z, x); NaN elsewhere."""
    lines = path.read_text().splitlines()
    names = lines[3].split("\t")[2::3]
    joints = np.full((frames, 17, 3), np.nan)
    for line in lines[5:]:
        cells = line.split("\t")
        if len(cells) < 2 or not cells[0].strip():
            continue
        t = int(float(cells[0]))  # Frame# counts from the first kept frame's index
        values = np.array([float(v) if v.strip() not in ("", "nan") else np.nan for v in cells[2:]])
        for k, name in enumerate(names):
            name = name.strip()
            if name in P2S_JOINTS and 0 <= t < frames:
                y, z, x = values[3 * k: 3 * k + 3]
                joints[t, P2S_JOINTS[name]] = (x, y, z)
    return joints


def score(joints: np.ndarray, kp: np.ndarray, cameras: list) -> dict[str, float]:
    """Figures of (T, 17, 3) joints against (C, T, 17, 3) keypoints, on the COMMON joints."""
    from eh_core.poses import LIMB_JOINTS, limb_cov_per_person

    j = joints[:, COMMON]
    valid = np.isfinite(j).all(axis=2)
    proj = np.stack([cam.world_to_pixel(j.reshape(-1, 3)).reshape(*j.shape[:2], 2) for cam in cameras])
    obs = kp[:, :, COMMON, 2] >= LIKELIHOOD
    err = np.linalg.norm(proj - kp[:, :, COMMON, :2], axis=3)
    err = np.where(obs & valid[None] & np.isfinite(err), err, np.nan)
    inl = err <= EVAL_THRESHOLD_PX
    with np.errstate(invalid="ignore"):
        mean_inlier = np.nansum(np.where(inl, err, 0), axis=0) / inl.sum(axis=0)
    used = valid & (inl.sum(axis=0) > 0)
    common = np.full_like(joints, np.nan)
    common[:, COMMON] = joints[:, COMMON]  # the same limbs for every method (no eye / ear limbs)
    cov = limb_cov_per_person(common, np.zeros(len(joints), int), np.arange(len(joints)))[0]
    lengths = np.linalg.norm(common[:, LIMB_JOINTS[:, 0]] - common[:, LIMB_JOINTS[:, 1]], axis=2)
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        med = np.nanmedian(lengths, axis=0)
        robust = 1.4826 * np.nanmedian(np.abs(lengths - med), axis=0) / med  # MAD-based: the typical frame
    return {"valid_fraction": float(valid.mean()),
            "reprojection_px_median": float(np.median(mean_inlier[used])) if used.any() else float("nan"),
            "inlier_ratio": float(inl.sum() / (obs & valid[None]).sum()),
            "bone_cov_median": float(np.nanmedian(cov)), "bone_cov_robust_median": float(np.nanmedian(robust)),
            "limbs": int(np.isfinite(cov).sum())}


def calibration_agreement(project: Path, poses) -> str:
    """Largest differences between Pose2Sim's converted calibration and our camera_poses."""
    import tomllib

    import cv2

    from eh_core.cameras.transforms import invert_rigid

    calib = tomllib.loads((project / "calibration" / "Calib_qualisys.toml").read_text())
    dR = dt = dK = 0.0
    for view in poses.views():
        cam, T = calib[view], invert_rigid(poses.pose(view))
        dR = max(dR, float(np.abs(cv2.Rodrigues(np.array(cam["rotation"]))[0] - T[:3, :3]).max()))
        dt = max(dt, float(np.abs(np.array(cam["translation"]) - T[:3, 3]).max()))
        i = poses.row(view)
        fx, fy, cx, cy = poses.params[i, :4]
        K = np.array([[fx, 0, cx - 0.5], [0, fy, cy - 0.5], [0, 0, 1]])  # COLMAP -> OpenCV pixel centres
        dK = max(dK, float(np.abs(np.array(cam["matrix"]) - K).max()))
    return f"max |dR| {dR:.1e}, max |dt| {dt:.1e} m, max |dK| {dK:.1e} px"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--frames", type=int, default=100)
    parser.add_argument("--work", type=Path, default=ROOT / ".bench" / "pose2sim_demo")
    parser.add_argument("--pose2sim-python", default="/work/venvs/pose2sim/bin/python")
    parser.add_argument("--reuse", action="store_true", help="score the products already in --work again")
    args = parser.parse_args()

    from eh_assets.defs.io_manager import read_product
    from eh_core.capture.pose2sim import import_pose2sim
    from eh_core.model_files import install_models
    from eh_core.poses import inlier_ratio

    install_models()
    data = args.work / "data"
    if args.reuse and (args.work / "storage" / "meshes").is_dir():  # score again without re-running the assets
        key, seconds, import_s = next((args.work / "storage" / "meshes").glob("*.parquet")).stem, {}, float("nan")
        fps = json.loads((data / "demo_single" / "metadata.json").read_text())["fps"]
    else:
        if args.work.exists():
            shutil.rmtree(args.work)
        t0 = time.perf_counter()
        fps = import_pose2sim(DEMO, data / "demo_single", max_frames=args.frames).fps
        import_s = time.perf_counter() - t0
        key, seconds = materialize(data, args.work / "storage")
    product = lambda asset: read_product(args.work / "storage" / asset / f"{key}.parquet")  # noqa: E731
    poses, p2d, p3d, refined = (product(a) for a in ("camera_poses", "poses_2d", "poses_3d", "poses_3d_refined"))
    views, frames = poses.views(), sorted(set(int(f) for f in p3d.frame))
    kp = keypoints_by_view(p2d, views, frames)
    cameras = [poses.posed_camera(v, -1) for v in views]

    def track(person: np.ndarray, frame: np.ndarray, joints: np.ndarray) -> np.ndarray:
        """(T, 17, 3) person 0's joints at the clip's frames (NaN where none)."""
        rows = np.flatnonzero(person == 0)
        out = np.full((len(frames), 17, 3), np.nan)
        out[[frames.index(int(f)) for f in frame[rows]]] = joints[rows]
        return out

    ours = np.where(p3d.valid[..., None], p3d.joints, np.nan)
    rows = {"eh poses_3d (RANSAC)": score(track(p3d.person, p3d.frame, ours), kp, cameras),
            "eh poses_3d_refined": score(track(refined.person, refined.frame, refined.joints), kp, cameras)}

    project = args.work / "pose2sim_project"
    shutil.rmtree(project, ignore_errors=True)
    (project / "calibration").mkdir(parents=True)
    shutil.copy(DEMO / "Config.toml", project / "Config.toml")
    shutil.copy(next((DEMO / "calibration").glob("*.qca.txt")), project / "calibration")
    write_openpose(kp, views, project)
    t0 = time.perf_counter()
    run = subprocess.run([args.pose2sim_python, str(ROOT / "benchmarks" / "pose2sim_reference.py"), str(project)],
                         capture_output=True, text=True)
    p2s_s = time.perf_counter() - t0
    (args.work / "pose2sim.log").write_text(run.stdout + run.stderr)
    if run.returncode == 0:
        print("our .qca reading vs Pose2Sim's Calib_qualisys.toml: " + calibration_agreement(project, poses))
        trc = sorted((project / "pose-3d").glob("*.trc"))[0]
        rows["Pose2Sim 0.10.49 triangulation"] = score(read_trc(trc, len(frames)), kp, cameras)
    else:
        print(f"Pose2Sim failed (exit {run.returncode}); its output is in {args.work / 'pose2sim.log'}:\n"
              + (run.stderr or run.stdout)[-2000:])

    print(f"Pose2Sim Demo_SinglePerson: {len(views)} cameras x {len(frames)} frames ({fps:g} fps); "
          f"import {import_s:.1f} s; Pose2Sim run {p2s_s:.1f} s")
    print("\n| method (13 joints, scored alike) | valid-joint fraction | median reprojection px | "
          "inlier ratio (<= 15 px) | bone-length CV (median of 12 limbs) | robust bone-length CV (MAD) |\n"
          "| --- | --- | --- | --- | --- | --- |")
    for name, r in rows.items():
        print(f"| {name} | {r['valid_fraction']:.3f} | {r['reprojection_px_median']:.1f} | {r['inlier_ratio']:.3f} | "
              f"{r['bone_cov_median']:.3f} | {r['bone_cov_robust_median']:.3f} |")
    errors = p3d.reprojection_error_px[p3d.valid]
    print(f"\neh poses_3d own figures (17 joints, inlier threshold 20 px): valid {p3d.valid.mean():.3f}, median "
          f"reprojection {np.median(errors):.1f} px, inlier ratio {inlier_ratio(p3d):.3f}")
    print("asset seconds: " + ", ".join(f"{k} {v:.1f}" for k, v in seconds.items()))


if __name__ == "__main__":
    main()
