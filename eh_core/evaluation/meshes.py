"""``meshes`` against a synthetic clip's ground-truth Anny bodies (``gt/body_params.parquet``,
``gt/persons.parquet``, ``gt/mesh_faces.parquet``, ``gt/joints3d.parquet``).

The fitted bodies live in the estimate's world (camera_poses'); ``world_to_gt`` (the Similarity
of ``eh_core.evaluation.camera_poses.world_to_ground_truth``, as for the pose keys) maps joints and
vertices into gt's world first. Rows pair by (person id, frame); only ``valid`` rows count.

Keys (metres):
- ``mesh_mpjpe_m``: fitted COCO-17 joints vs gt joints (gt's joints are Anny's own regressor).
- ``mesh_pve_m``: per-vertex error vs the gt mesh. Only defined for the same topology: for an
  Anny fit (gt bodies are Anny bodies) vertex to vertex; for any other model NaN, since there is
  no vertex correspondence (SMPL's 6,890 vertices vs Anny's 13,718) and a nearest-point stand-in
  would be the Chamfer key again.
- ``mesh_chamfer_m``: bidirectional Chamfer distance between the fitted and gt surfaces, each
  sampled evenly (``eh_core.metrics.meshes.mesh_chamfer``), on ``CHAMFER_FRAMES`` evenly spaced
  valid frames per person: surface sampling costs ~0.1 s a mesh, and neighbouring frames of a
  smooth track add little. Needs the fitted model to rebuild vertices (NaN when none is given
  for a non-Anny fit).
- ``mesh_persons_fitted``, ``mesh_persons_skipped``: counts.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from eh_core.capture.groundtruth import GTBodyParams, GTMeshFaces, GTPersons, read_product_file
from eh_core.evaluation.poses import joint_errors_m
from eh_core.metrics.meshes import mesh_chamfer, pve

CHAMFER_FRAMES = 5  # per person, evenly spaced over its valid frames
# Surface points per mesh (mesh_chamfer's default). Sampling has a floor: two independent even
# samplings of one Anny surface are 9.8 mm apart at 3,000 points, 7.6 mm at 5,000 (measured,
# docs/meshes.md). Both surfaces are sampled with the same seed, so for two Anny meshes (same
# triangles, similar areas) the samples nearly correspond and most of that floor cancels.
CHAMFER_SAMPLES = 5000
KEYS = ("mesh_mpjpe_m", "mesh_pve_m", "mesh_chamfer_m", "mesh_persons_fitted", "mesh_persons_skipped")


def gt_vertices(gt_capture_dir: Path, person: int, frames: np.ndarray) -> np.ndarray:
    """(T, V, 3) ground-truth world vertices of ``person`` at ``frames``, rebuilt from the stored
    Anny parameters with ``eh_core.synth.people.rebuild_vertices``. KeyError for a missing row."""
    from eh_core.synth.people import rebuild_vertices

    gt_dir = Path(gt_capture_dir) / "gt"
    params = read_product_file(gt_dir / "body_params.parquet", GTBodyParams)
    persons = read_product_file(gt_dir / "persons.parquet", GTPersons)
    index = {(int(p), int(f)): i for i, (p, f) in enumerate(zip(params.person_id, params.frame))}
    missing = [int(f) for f in frames if (int(person), int(f)) not in index]
    if missing:
        raise KeyError(f"{gt_dir / 'body_params.parquet'}: no row for person {person} at frames {missing}")
    rows = np.array([index[(int(person), int(f))] for f in frames], dtype=np.int64)
    return rebuild_vertices(persons.phenotype_dict(int(person)), params.pose[rows], params.root[rows]).astype(np.float64)


def _default_body(model: str):
    if model != "anny":
        return None
    from eh_core.body.anny_model import AnnyBody

    return AnnyBody()


def evaluate_meshes(meshes, gt_capture_dir: Path, world_to_gt=None, body=None, truth: tuple | None = None) -> dict[str, float]:
    """The mesh keys of ``eh eval annotation`` (module docstring). ``body``: the BodyModel the
    product was fitted with (default: a new AnnyBody for an Anny fit; none for another model).
    ``truth``: (person, frame, joints (M, 17, 3)) instead of ``gt/`` — only ``mesh_mpjpe_m`` is
    measured then (no reference mesh: ``mesh_pve_m`` / ``mesh_chamfer_m`` NaN)."""
    from eh_core.meshes import mesh_vertices

    gt_capture_dir = Path(gt_capture_dir)
    to_gt = (lambda x: np.asarray(x, float)) if world_to_gt is None else (lambda x: world_to_gt.apply(np.asarray(x, float)))
    valid = np.asarray(meshes.valid, bool)
    nan = float("nan")
    out = {"mesh_mpjpe_m": nan, "mesh_pve_m": nan, "mesh_chamfer_m": nan,
           "mesh_persons_fitted": float(len(meshes.persons())), "mesh_persons_skipped": float(len(meshes.skipped))}
    if not valid.any():
        return out
    err = joint_errors_m(to_gt(meshes.joints[valid]), meshes.person[valid], meshes.frame[valid], gt_capture_dir, truth)
    finite = err[np.isfinite(err)]
    out["mesh_mpjpe_m"] = float(finite.mean()) if finite.size else nan
    if truth is not None:
        return out
    body = body if body is not None else _default_body(meshes.model)
    if body is None:
        return out
    faces_gt = read_product_file(gt_capture_dir / "gt" / "mesh_faces.parquet", GTMeshFaces).faces
    same_topology = meshes.model == "anny"
    pve_sum, pve_count, chamfers = 0.0, 0, []
    for person in meshes.persons():
        rows = meshes.rows(person)
        frames = meshes.frame[rows][valid[rows]]
        if frames.size == 0:
            continue
        pred = to_gt(mesh_vertices(meshes, body, person, frames))
        truth = gt_vertices(gt_capture_dir, person, frames)
        if same_topology:
            pve_sum += pve(pred, truth) * len(frames)
            pve_count += len(frames)
        pick = np.unique(np.linspace(0, len(frames) - 1, min(CHAMFER_FRAMES, len(frames))).round().astype(int))
        chamfers.append(mesh_chamfer(pred[pick], body.faces, truth[pick], faces_gt, samples=CHAMFER_SAMPLES))
    if pve_count:
        out["mesh_pve_m"] = pve_sum / pve_count  # frame-weighted, as MPJPE
    if chamfers:
        out["mesh_chamfer_m"] = float(np.mean(chamfers))
    return out
