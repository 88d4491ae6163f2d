"""Body meshes of a clip: one body-model fit per person track of ``poses_3d_refined`` (paper
sec. 3, "Mesh recovery", eq. 2; the fit itself is ``eh_core.mesh_fitting.fit_track``).

The product stores parameters, not vertices: a 600-frame Anny track is ~80 kB of parameters but
~200 MB of vertices. :func:`mesh_vertices` rebuilds the vertices of any frames on demand with
the body model the product names.
"""

from __future__ import annotations

import dataclasses
import os
from concurrent.futures import ThreadPoolExecutor, as_completed
from contextlib import contextmanager

import numpy as np
import torch

from eh_core.body.interface import BodyModel, BodyParams
from eh_core.mesh_fitting import FitSettings, MeshFit, SkippedTrack, fit_track
from eh_core.poses import Poses3DRefined
from eh_core.products import Product
from eh_core.progress import track


@dataclasses.dataclass(frozen=True)
class Meshes(Product):
    """One row per (fitted person, frame) (N rows); skipped persons have no rows.

    Columns:
        person, frame   (N,) int
        shape           (N, S) f8     the person's one shape, repeated on each of its rows
        pose            (N, K, 3) f8  rotation vectors of the model's K articulated joints
        global_orient   (N, 3) f8     rotation vector; ``x_world = R x_model + transl``
        transl          (N, 3) f8     metres (the model origin: the pelvis)
        joints          (N, 17, 3) f8 the fitted model's COCO-17 joints, world metres
        joint_error_m   (N,) f8       mean distance of the fitted joints to the observed ones;
                                      NaN in a frame with no observed joint
        valid           (N,) bool     the frame had enough observed joints to be fitted (the
                                      others are bridged by the temporal term only)
    Attributes:
        model         body model name: "anny" or "smpl" (rebuild with the same model)
        fps           frame rate the temporal term used
        fit_error_m   {person: mean joint_error_m over its valid frames, metres}
        skipped       {person: {"reason": str, "num_valid_frames": int}}
        fit_config    the FitSettings used, as a dict (weights nested)
    Person ids are JSON keys, hence ``str`` in the dicts.
    """

    SCHEMA_VERSION = 1
    # The fit gives every row parameters (frames without observations are bridged), never NaN.
    FINITE_COLUMNS = ("shape", "pose", "global_orient", "transl")

    person: np.ndarray
    frame: np.ndarray
    shape: np.ndarray
    pose: np.ndarray
    global_orient: np.ndarray
    transl: np.ndarray
    joints: np.ndarray
    joint_error_m: np.ndarray
    valid: np.ndarray
    model: str
    fps: float
    fit_error_m: dict
    skipped: dict
    fit_config: dict

    def select(self, rows) -> "Meshes":
        """The product restricted to ``rows`` (a boolean mask or indices over the N rows); the
        attributes are kept (a person's ``fit_error_m`` stays its whole-track figure)."""
        cols = {f.name: getattr(self, f.name)[rows] for f in dataclasses.fields(self)
                if isinstance(getattr(self, f.name), np.ndarray)}
        return dataclasses.replace(self, **cols)

    def persons(self) -> list[int]:
        """Fitted person ids, ascending."""
        return sorted(int(p) for p in np.unique(self.person))

    def rows(self, person: int, frames=None) -> np.ndarray:
        """Row indices of ``person`` (frames ascending), or of exactly ``frames`` (in that order).

        Raises KeyError naming the person or the frames it has no row for."""
        rows = np.flatnonzero(self.person == int(person))
        if rows.size == 0:
            why = f" (skipped: {self.skipped[str(int(person))]['reason']})" if str(int(person)) in self.skipped else ""
            raise KeyError(f"person {int(person)} has no mesh{why}; fitted persons: {self.persons()}")
        rows = rows[np.argsort(self.frame[rows])]
        if frames is None:
            return rows
        by_frame = {int(f): int(r) for f, r in zip(self.frame[rows], rows)}
        wanted = [int(f) for f in np.atleast_1d(frames)]
        missing = [f for f in wanted if f not in by_frame]
        if missing:
            raise KeyError(f"person {int(person)} has no mesh row for frame(s) {missing}")
        return np.array([by_frame[f] for f in wanted], dtype=np.int64)

    def params(self, person: int, body: BodyModel, frames=None) -> BodyParams:
        """The body-model parameters of ``person`` at ``frames`` (default: all its frames)."""
        if body.name != self.model:
            raise ValueError(f"meshes were fitted with {self.model!r}; got a {body.name!r} body model")
        rows = self.rows(person, frames)
        t = lambda a: torch.as_tensor(np.ascontiguousarray(a), dtype=body.dtype, device=body.device)  # noqa: E731
        return BodyParams(t(self.shape[rows[0]]), t(self.pose[rows]), t(self.global_orient[rows]), t(self.transl[rows]))


@contextmanager
def _torch_threads_for(body: BodyModel):
    """One torch thread on CPU: the fit is thousands of tiny batched ops, where OpenMP threads
    on a loaded machine cost more than they give (measured 2-5x slower with 2 threads on the
    shared 2-core machine, docs/meshes.md). On CUDA the host thread count does not matter."""
    if body.device.type == "cuda":
        yield
        return
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def fit_meshes(poses: Poses3DRefined, body: BodyModel, fps: float, config: FitSettings | None = None,
               filled_joint_weight: float = 0.0, workers: int | None = None) -> tuple[Meshes, dict[int, SkippedTrack]]:
    """Fits ``body`` to every person track of ``poses`` (``fit_track``, one call per person).

    The keypoint targets are the refined joints the triangulation observed (``poses.observed``)
    with weight 1; joints the refinement only filled in get ``filled_joint_weight`` (default 0:
    they are interpolations, and counting them would let a barely-seen track pass the
    ``min_valid_frames`` rule). Returns the product and {person: SkippedTrack} for the tracks
    with too few valid frames (also recorded in ``Meshes.skipped``).

    ``workers`` tracks are fitted at once (default: one per CPU core this process may use, at
    most one per track), each on one torch thread: the tracks are independent, so the product is
    the same for any ``workers`` (``tests/core/test_meshes.py``).
    """
    cfg = config or FitSettings()
    if not 0.0 <= filled_joint_weight <= 1.0:
        raise ValueError(f"filled_joint_weight must be in [0, 1], got {filled_joint_weight}")
    if workers is not None and workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    targets: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
    for person in sorted(int(p) for p in np.unique(poses.person)):
        rows = np.flatnonzero(poses.person == person)
        rows = rows[np.argsort(poses.frame[rows])]
        joints = poses.joints[rows]
        finite = np.isfinite(joints).all(-1)
        confidence = np.where(poses.observed[rows], 1.0, filled_joint_weight) * finite
        targets[person] = (poses.frame[rows], joints, confidence)
    workers = max(1, min(workers or _usable_cores(), len(targets)))
    fits: dict[int, tuple[np.ndarray, MeshFit]] = {}
    skipped: dict[int, SkippedTrack] = {}
    # Threads, not processes: the fit is torch ops, which release the GIL, and the body model is
    # shared read-only (a process per track would load it again: seconds and hundreds of MB).
    with _torch_threads_for(body), ThreadPoolExecutor(max_workers=workers, thread_name_prefix="mesh-fit") as pool:
        futures = {pool.submit(fit_track, body, joints, fps=fps, confidence=confidence, config=cfg): person
                   for person, (_, joints, confidence) in targets.items()}
        for future in track(as_completed(futures), "mesh fitting (persons)", total=len(futures)):
            person = futures[future]
            out = future.result()
            if isinstance(out, SkippedTrack):
                skipped[person] = out
            else:
                fits[person] = (targets[person][0], out)
    skipped = dict(sorted(skipped.items()))
    return _assemble(fits, skipped, body, fps, cfg), skipped


def _usable_cores() -> int:
    """CPU cores this process may run on (its affinity, which a container or ``taskset`` narrows)."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def _assemble(fits: dict[int, tuple[np.ndarray, MeshFit]], skipped: dict[int, SkippedTrack], body: BodyModel,
              fps: float, cfg: FitSettings) -> Meshes:
    """The product from {person: (frames (T,), MeshFit)}: persons ascending, frames ascending."""
    per_row = {"shape": (body.num_shape,), "pose": (body.num_pose_joints, 3), "global_orient": (3,),
               "transl": (3,), "joints": (17, 3), "joint_error_m": ()}
    cols: dict[str, list[np.ndarray]] = {k: [np.zeros((0, *v))] for k, v in per_row.items()}
    cols.update(person=[np.zeros(0, np.int64)], frame=[np.zeros(0, np.int64)], valid=[np.zeros(0, bool)])
    for person, (frames, fit) in sorted(fits.items()):
        cols["person"].append(np.full(len(frames), person, dtype=np.int64))
        cols["frame"].append(np.asarray(frames, np.int64))
        cols["shape"].append(np.repeat(fit.shape[None], len(frames), 0))
        for key in ("pose", "global_orient", "transl", "joints", "joint_error_m"):
            cols[key].append(np.asarray(getattr(fit, key), np.float64))
        cols["valid"].append(np.asarray(fit.valid, bool))
    return Meshes(
        **{k: np.concatenate(v) for k, v in cols.items()},
        model=str(body.name), fps=float(fps),
        fit_error_m={str(p): fit.fit_error_m for p, (_, fit) in sorted(fits.items())},
        skipped={str(p): {"reason": s.reason, "num_valid_frames": int(s.num_valid_frames)}
                 for p, s in sorted(skipped.items())},
        fit_config=dataclasses.asdict(cfg),
    )


def mesh_vertices(meshes: Meshes, body: BodyModel, person: int, frames=None) -> np.ndarray:
    """(T, V, 3) world vertices (metres, float64) of ``person`` at ``frames`` (default: all its
    frames, ascending), rebuilt with ``body``, which must be the model the product names.
    Raises KeyError for an unknown person or frame, ValueError for another body model."""
    params = meshes.params(person, body, frames)
    with torch.no_grad():
        return body.vertices(params).detach().cpu().numpy().astype(np.float64)


def meshes_thumbnail(manifest, camera_poses, meshes: Meshes, body: BodyModel, view: str | None = None,
                     frame: int | None = None, max_width: int = 384) -> tuple[bytes, str, int]:
    """PNG of one view and frame (default: the first exo camera at the middle frame) with the
    fitted mesh of every person valid there drawn over the image, in the person's colour
    (``eh_core.drawing.draw_meshes``). Returns (png, view, frame); ValueError naming an image
    that cannot be read."""
    from eh_core.drawing import draw_meshes, encode_png, thumbnail_view_image

    image, view, frame = thumbnail_view_image(manifest, view, frame)
    drawn = []
    for person in meshes.persons():
        hit = np.flatnonzero((meshes.person == person) & (meshes.frame == frame) & meshes.valid)
        if hit.size:
            drawn.append((person, mesh_vertices(meshes, body, person, [frame])[0], body.faces))
    draw_meshes(image, camera_poses.posed_camera(view, frame), drawn)
    return encode_png(image, max_width), view, frame


def meshes_from_ground_truth(capture_dir, body) -> Meshes:
    """The ground-truth bodies of a synthetic capture (``gt/``) as a Meshes product of an
    ``AnnyBody`` (exact: gt bodies are Anny bodies that bend only the bones AnnyBody fits;
    ``joint_error_m`` is 0, every row valid, joints are gt's). An oracle for tests and for training
    downstream models on true meshes, as ``camera_poses_from_ground_truth`` is for cameras.
    Raises ValueError when a gt body bends a bone the model does not fit."""
    from pathlib import Path

    from eh_core.capture.groundtruth import GTBodyParams, GTCameras, GTJoints3D, GTPersons, read_product_file

    if body.name != "anny":
        raise ValueError(f"ground-truth bodies are Anny bodies; got a {body.name!r} body model")
    gt_dir = Path(capture_dir) / "gt"
    params = read_product_file(gt_dir / "body_params.parquet", GTBodyParams)
    persons = read_product_file(gt_dir / "persons.parquet", GTPersons)
    joints = read_product_file(gt_dir / "joints3d.parquet", GTJoints3D)
    joint_row = {(int(p), int(f)): i for i, (p, f) in enumerate(zip(joints.person_id, joints.frame))}
    parts: dict[str, list[np.ndarray]] = {k: [] for k in ("person", "frame", "shape", "pose", "global_orient", "transl", "joints")}
    for person in sorted(int(p) for p in np.unique(params.person_id)):
        rows = np.flatnonzero(params.person_id == person)
        rows = rows[np.argsort(params.frame[rows])]
        p, dropped = body.params_from_anny(persons.phenotype_dict(person), params.pose[rows], params.root[rows])
        if dropped > 1e-6:
            raise ValueError(f"{gt_dir / 'body_params.parquet'}: person {person} bends bones the model does not fit "
                             f"(up to {dropped:.3g} rad)")
        values = p.numpy()
        frames = params.frame[rows].astype(np.int64)
        parts["person"].append(np.full(len(rows), person, dtype=np.int64))
        parts["frame"].append(frames)
        parts["shape"].append(np.repeat(values["shape"][None], len(rows), 0))
        for key in ("pose", "global_orient", "transl"):
            parts[key].append(values[key])
        parts["joints"].append(np.stack([joints.joints[joint_row[(person, int(f))]] for f in frames]))
    cols = {k: np.concatenate(v) for k, v in parts.items()}
    n = len(cols["person"])
    return Meshes(**cols, joint_error_m=np.zeros(n), valid=np.ones(n, bool), model=body.name,
                  fps=float(read_product_file(gt_dir / "cameras.parquet", GTCameras).fps),
                  fit_error_m={str(p): 0.0 for p in np.unique(cols["person"])}, skipped={},
                  fit_config={"source": "ground truth"})
