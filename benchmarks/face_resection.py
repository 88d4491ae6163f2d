"""The face resection stage (``eh_core.calibration.face_resection``) on one clip: the solve's exo
camera errors against gt before and after it, after 1, 2 and 3 rounds, and the gt-free figures
(the resection's largest move, the faces' agreement).

    .venv/bin/python benchmarks/face_resection.py data_samples/fencing_s02 [--slide-cm 2.4 -5.9 ...]

``--slide-cm``: before the rig BA, slide each exo camera of the SfM model this far along the ring
(tangentially, cycling through the list) and turn it to keep the scene 6 m in front in place (the
valley's direction), so the BA starts in another place of the valley: does it come back, and does
the resection? Runs the solve's stages (``eh_core.calibration.solve``) on one BLAS thread, as the
solve does. Prints tables.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation
from threadpoolctl import threadpool_limits

from eh_core.calibration import solve
from eh_core.calibration.face_resection import FaceResectionSettings, resect_exo_cameras, with_resection
from eh_core.calibration.settings import CameraPosesSettings
from eh_core.calibration.wearer_faces import face_agreement
from eh_core.cameras.transforms import invert_rigid
from eh_core.evaluation.camera_poses import camera_pose_errors, evaluate_camera_poses

SCENE_DEPTH_M = 6.0  # the compensating turn keeps the point this far along the optical axis in place


def slide_exo(recon, exo: list[str], metres_per_unit: float, slides_m: list[float]):
    """``recon`` with each exo camera's images moved ``slides_m[k]`` along the ring (SfM units via
    ``metres_per_unit``) and turned to keep the point ``SCENE_DEPTH_M`` ahead in place."""
    T = dict(recon.T_cam_world)
    names = {c: [n for n in T if solve.image_group(n) == c] for c in exo}
    centres = {c: np.mean([invert_rigid(T[n])[:3, 3] for n in names[c]], axis=0) for c in exo}
    ring = np.mean(list(centres.values()), axis=0)
    up = -np.mean([invert_rigid(T[n])[:3, 1] for c in exo for n in names[c]], axis=0)  # image y points down
    up /= np.linalg.norm(up)
    for k, c in enumerate(exo):
        tangent = np.cross(up, centres[c] - ring)
        tangent /= np.linalg.norm(tangent)
        for n in names[c]:
            T_world_cam = invert_rigid(T[n])
            centre, axis = T_world_cam[:3, 3], T_world_cam[:3, 2]
            moved = centre + slides_m[k % len(slides_m)] / metres_per_unit * tangent
            target = centre + SCENE_DEPTH_M / metres_per_unit * axis
            new_axis = (target - moved) / np.linalg.norm(target - moved)
            turn = np.cross(axis, new_axis)
            angle = np.arcsin(min(np.linalg.norm(turn), 1.0))
            R = Rotation.from_rotvec(turn / max(np.linalg.norm(turn), 1e-12) * angle).as_matrix()
            T_world_cam[:3, :3] = R @ T_world_cam[:3, :3]
            T_world_cam[:3, 3] = moved
            T[n] = invert_rigid(T_world_cam)
    return dataclasses.replace(recon, T_cam_world=T)


def solve_stages(clip: Path, slides_m: list[float]):
    """(product before the resection, anchors, skeletons) of the default solve's stages."""
    config = CameraPosesSettings()
    inputs = solve.read_inputs(solve._manifest(clip), config)
    recon = solve.reconstruct_clip(inputs, config)
    fits, _ = solve.align_with_files(inputs, recon, config)
    if slides_m:
        recon = slide_exo(recon, list(inputs.manifest.exo_cameras), fits.S_vio_sfm[inputs.devices[0]].scale, slides_m)
    recon, S_vio_sfm, _ = solve.adjust_rig(inputs, recon, fits, config)
    world = solve.ground(inputs, recon, S_vio_sfm, config)
    product = solve.assemble(inputs, recon, fits, world)
    anchors = {c: world.S_final_sfm.apply(recon.points3D[np.unique(rows)]) for c, (rows, _) in recon.observations.items()}
    return product, anchors, inputs.skeletons


def row(label: str, poses, clip: Path, skeletons) -> str:
    figures = evaluate_camera_poses(poses, clip)
    errors = camera_pose_errors(poses, clip)
    per = " ".join(f"{100 * p:.2f}" for p, exo in zip(errors["position_m"], errors["exo"]) if exo)
    faces = face_agreement(poses, skeletons)["face_error_median_sigmas"]
    return (f"| {label} | {figures['camera_rotation_error_deg_median']:.4f} | "
            f"{100 * figures['camera_position_error_m_median']:.3f} | {faces:.3f} | {per} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("clip", type=Path)
    parser.add_argument("--slide-cm", type=float, nargs="*", default=[])
    args = parser.parse_args()
    with threadpool_limits(limits=1, user_api="blas"):
        t0 = time.perf_counter()
        product, anchors, skeletons = solve_stages(args.clip, [s / 100 for s in args.slide_cm])
        print(f"# solve stages {time.perf_counter() - t0:.0f} s; slides (cm): {args.slide_cm or 'none'}")
        print("| poses | rotation median deg | position median cm | faces (sigmas) | exo centre errors cm |")
        print("| --- | ---: | ---: | ---: | --- |")
        print(row("rig BA (no resection)", product, args.clip, skeletons))
        for rounds in (1, 2, 3):
            t0 = time.perf_counter()
            result = resect_exo_cameras(product, skeletons, anchors, FaceResectionSettings(rounds=rounds))
            seconds = time.perf_counter() - t0
            label = (f"resection, {rounds} round(s), {seconds:.0f} s, largest move "
                     f"{100 * result.figures()['shift_m_max']:.2f} cm, kept {result.kept or 'none'}")
            print(row(label, with_resection(product, result), args.clip, skeletons))


if __name__ == "__main__":
    main()
