"""2D keypoints, triangulated and refined 3D poses of a clip (paper sec. 3, "2D / 3D human pose").

``estimate_poses_2d``: a top-down estimator (``eh_core.pose2d``) inside every visible
``boxes_2d`` box of the exo and ego RGB views, then the official cleaning rules.
``triangulate_poses``: per (person, frame, joint) the 2D points of every view whose box of that
person survived cleaning (confident keypoints only, NaN elsewhere), RANSAC-triangulated
(``eh_core.triangulation``) in one call for the whole clip. Exo cameras only by default, as the
official code does for 3D pose; ``use_ego_rgb`` adds the ego RGB views (cameras move, so then one
call per frame).
``refine_poses``: eq. 1 per person over the whole clip (``eh_core.pose_refinement``).
"""

from __future__ import annotations

import dataclasses
import warnings

import cv2
import numpy as np
from threadpoolctl import threadpool_limits

from eh_core.boxes import Boxes2D
from eh_core.camera_poses import CameraPoses
from eh_core.capture.manifest import ClipManifest
from eh_core.pose2d.cleaning import CleaningSettings, clean_poses
from eh_core.pose2d.interface import PoseEstimator2D
from eh_core.pose2d.swaps import mirrored_views
from eh_core.pose_refinement import RefinementWeights, refine_track
from eh_core.products import Product
from eh_core.skeleton import COCO_FLIP, LIMB_JOINTS, LIMB_NAMES, expected_keypoint_error_px, limb_length_cov
from eh_core.triangulation import DEFAULT_INLIER_THRESHOLD_PX, triangulate

NUM_JOINTS = 17


@dataclasses.dataclass(frozen=True)
class Poses2D(Product):
    """One row per (view, frame, person) box given to the estimator (N rows).

    Columns:
        view, frame, person  (N,) str / int / int  person = wearer id (from boxes_2d)
        box         (N, 4) f8        the box given to the estimator ``[x0, y0, x1, y1]``
        keypoints   (N, 17, 3) f8    the estimator's ``x, y, conf`` (pixels; NaN: no estimate)
        confident   (N, 17) bool     conf >= the view's threshold
        kept        (N,) bool        the person-view survived cleaning
        reason      (N,) str         "" when kept, else no_estimate / few_keypoints / duplicate
        is_ego      (N,) bool        an ego RGB view (the ego threshold applied)
    Attributes:
        estimator  the estimator's source; cleaning  CleaningSettings as a dict
    """

    SCHEMA_VERSION = 1

    view: np.ndarray
    frame: np.ndarray
    person: np.ndarray
    box: np.ndarray
    keypoints: np.ndarray
    confident: np.ndarray
    kept: np.ndarray
    reason: np.ndarray
    is_ego: np.ndarray
    estimator: str
    cleaning: dict


@dataclasses.dataclass(frozen=True)
class Poses3D(Product):
    """One row per (person, frame) over every person of poses_2d and every clip frame (N rows).

    Columns:
        person, frame          (N,) int
        joints                 (N, 17, 3) f8  world, metres; NaN where not valid
        valid                  (N, 17) bool   enough inlier views
        observed               (N, 17, C) bool views that offered a 2D point
        inliers                (N, 17, C) bool views within the inlier threshold
        reprojection_error_px  (N, 17) f8     mean over the inlier views; NaN where not valid
        uncertainty_m          (N, 17) f8     first-order 3D error of the joint from its inlier views'
                                              expected 2D errors (``TriangulationResult.uncertainty``;
                                              NaN where not valid or unweighted: ``weigh_by_box_scale``)
    Attributes:
        views     the C view ids, column order of observed / inliers
        settings  TriangulationSettings as a dict
        left_right_swaps  2D poses mirrored before the second pass (``fix_left_right_swaps``)
    """

    SCHEMA_VERSION = 2

    person: np.ndarray
    frame: np.ndarray
    joints: np.ndarray
    valid: np.ndarray
    observed: np.ndarray
    inliers: np.ndarray
    reprojection_error_px: np.ndarray
    uncertainty_m: np.ndarray
    views: list
    settings: dict
    left_right_swaps: int = 0

    def track(self, person: int) -> tuple[np.ndarray, np.ndarray]:
        """(frames (T,), joints (T, 17, 3)) of one person, frames ascending."""
        rows = np.flatnonzero(self.person == person)
        rows = rows[np.argsort(self.frame[rows])]
        return self.frame[rows], self.joints[rows]


@dataclasses.dataclass(frozen=True)
class Poses3DRefined(Product):
    """One row per (person, frame), rows as in Poses3D (N rows).

    Columns:
        person, frame  (N,) int
        joints         (N, 17, 3) f8  refined, world metres (gaps filled; NaN only for a joint
                                      never triangulated in the person's track)
        observed       (N, 17) bool   the joint was valid in poses_3d (the refinement's data)
    Attributes:
        weights       RefinementWeights as a dict; temporal_order  1 or 2
        limb_names    the L limbs (eh_core.skeleton)
        limb_lengths  {person: (L,) fitted lengths, metres}
        reports       {person: {success, message, num_evaluations, terms}}
    """

    SCHEMA_VERSION = 1

    person: np.ndarray
    frame: np.ndarray
    joints: np.ndarray
    observed: np.ndarray
    weights: dict
    temporal_order: int
    limb_names: list
    limb_lengths: dict
    reports: dict

    def track(self, person: int) -> tuple[np.ndarray, np.ndarray]:
        rows = np.flatnonzero(self.person == person)
        rows = rows[np.argsort(self.frame[rows])]
        return self.frame[rows], self.joints[rows]


@dataclasses.dataclass(frozen=True)
class TriangulationSettings:
    """Defaults: ``eh_core.triangulation`` (the official angular threshold at f = 1,000 px)."""

    inlier_threshold_px: float = DEFAULT_INLIER_THRESHOLD_PX
    min_views: int = 2
    method: str = "ransac"
    use_ego_rgb: bool = False
    """Official code: exo cameras only for 3D pose."""
    exo_views: tuple[str, ...] | None = None
    """None: every exo camera (benchmarks pick subsets)."""
    weigh_by_box_scale: bool = True
    """Refine each 3D joint with every view's residual in units of its expected 2D error, which
    grows with the person's box (``eh_core.skeleton.expected_keypoint_error_px``), not in pixels;
    False: pixels, as the official code (docs/poses-3d.md, "Noise-aware triangulation")."""
    calibration_noise_px: float = 1.0
    """Added in quadrature to each keypoint's expected error: the cameras' own error."""
    inlier_threshold_sigmas: float | None = 6.0
    """With ``weigh_by_box_scale``: an inlier is also within this many expected errors."""
    fix_left_right_swaps: bool = True
    """Mirror the 2D poses whose left and right the first pass's 3D joints say are exchanged, and
    triangulate again (``eh_core.pose2d.swaps``)."""


# ------------------------------------------------------------------------------ 2D


def _is_ego_rgb(manifest: ClipManifest) -> dict[str, bool | None]:
    """view -> True (ego RGB), False (exo), None (other streams: not estimated)."""
    out: dict[str, bool | None] = {}
    for view, kind, stream in zip(manifest.view, manifest.kind, manifest.stream):
        out[str(view)] = False if kind == "exo" else (True if stream == "rgb" else None)
    return out


def estimate_poses_2d(manifest: ClipManifest, boxes: Boxes2D, estimator: PoseEstimator2D,
                      settings: CleaningSettings = CleaningSettings()) -> Poses2D:
    """Keypoints in every visible box of the exo and ego RGB views, then cleaning."""
    ego_of = _is_ego_rgb(manifest)
    role = np.array([ego_of.get(str(v)) for v in boxes.view], dtype=object)
    rows = np.flatnonzero(np.asarray(boxes.visible, bool) & np.array([r is not None for r in role], bool))
    view, frame, person = boxes.view[rows], boxes.frame[rows].astype(np.int64), boxes.person[rows].astype(np.int64)
    box = boxes.boxes[rows]
    is_ego = np.array([bool(r) for r in role[rows]], dtype=bool)
    keypoints = np.asarray(estimator.estimate(manifest, view, frame, box), dtype=np.float64).reshape(-1, NUM_JOINTS, 3)
    cleaned = clean_poses(view, frame, box, keypoints, is_ego, settings)
    return Poses2D(view=np.asarray(view, dtype=str), frame=frame, person=person, box=box, keypoints=keypoints,
                   confident=cleaned.confident, kept=cleaned.kept, reason=cleaned.reason, is_ego=is_ego,
                   estimator=str(estimator.source), cleaning=dataclasses.asdict(settings))


# ------------------------------------------------------------------------------ 3D


def triangulate_poses(poses2d: Poses2D, camera_poses: CameraPoses, manifest: ClipManifest,
                      settings: TriangulationSettings = TriangulationSettings()) -> Poses3D:
    """RANSAC triangulation of every (person, frame, joint) of the clip; with
    ``fix_left_right_swaps`` a second pass after mirroring the 2D poses that the first pass's
    joints say are swapped (``eh_core.pose2d.swaps``)."""
    exo = list(settings.exo_views) if settings.exo_views is not None else manifest.exo_cameras
    views = [v for v in exo if v in set(camera_poses.views())]
    if settings.use_ego_rgb:
        views += [v for v, ego in _is_ego_rgb(manifest).items() if ego]
    if len(views) < 2:
        raise ValueError(f"poses_3d: {len(views)} posed views to triangulate from in {manifest.root}")
    grid = _Grid(poses2d, views, manifest)
    noise = np.hypot(expected_keypoint_error_px(poses2d.box), settings.calibration_noise_px)
    keypoints, confident = poses2d.keypoints, poses2d.confident
    result = _triangulate_grid(grid, keypoints, confident, noise, camera_poses, settings)
    swapped = np.zeros(len(poses2d.view), bool)
    if settings.fix_left_right_swaps:
        swapped[grid.rows] = _swapped_rows(grid, keypoints, confident, noise, result, camera_poses)
        if swapped.any():
            keypoints, confident = keypoints.copy(), confident.copy()
            keypoints[swapped] = keypoints[swapped][:, COCO_FLIP]
            confident[swapped] = confident[swapped][:, COCO_FLIP]
            result = _triangulate_grid(grid, keypoints, confident, noise, camera_poses, settings)
    joints, valid, inliers, error, uncertainty = result
    P, T, C = len(grid.persons), len(grid.frames), len(views)
    observed = grid.gather(confident, keypoints)[1] > 0
    return Poses3D(
        person=np.repeat(grid.persons, T), frame=np.tile(grid.frames, P), joints=joints.reshape(-1, NUM_JOINTS, 3),
        valid=valid.reshape(-1, NUM_JOINTS),
        observed=np.moveaxis(observed, 0, -1).reshape(-1, NUM_JOINTS, C),
        inliers=np.moveaxis(inliers, 0, -1).reshape(-1, NUM_JOINTS, C),
        reprojection_error_px=error.reshape(-1, NUM_JOINTS), uncertainty_m=uncertainty.reshape(-1, NUM_JOINTS),
        views=views, settings=dataclasses.asdict(settings), left_right_swaps=int(swapped.sum()),
    )


class _Grid:
    """Where each kept 2D pose of the triangulated views goes in the (C views, P persons, T frames)
    grid: ``rows`` (K,) its Poses2D rows, ``cells`` (K, 3) their (view, person, frame) indices."""

    def __init__(self, poses2d: Poses2D, views: list[str], manifest: ClipManifest) -> None:
        self.views = views
        self.persons = np.unique(poses2d.person).astype(np.int64)
        self.frames = np.asarray(sorted(int(f) for f in manifest.frames), dtype=np.int64)
        view_col = {v: c for c, v in enumerate(views)}
        person_row = {int(p): i for i, p in enumerate(self.persons)}
        frame_col = {int(f): i for i, f in enumerate(self.frames)}
        rows, cells = [], []
        for i in np.flatnonzero(poses2d.kept):
            c = view_col.get(str(poses2d.view[i]))
            t = frame_col.get(int(poses2d.frame[i]))
            if c is not None and t is not None:
                rows.append(i)
                cells.append((c, person_row[int(poses2d.person[i])], t))
        self.rows = np.asarray(rows, dtype=np.int64)
        self.cells = np.asarray(cells, dtype=np.int64).reshape(-1, 3)

    def gather(self, confident, keypoints, noise=None):
        """points (C, P, T, 17, 2), conf (C, P, T, 17) and noise (same, NaN where missing) of the
        confident keypoints."""
        shape = (len(self.views), len(self.persons), len(self.frames), NUM_JOINTS)
        points, conf, sigma = np.full((*shape, 2), np.nan), np.zeros(shape), np.full(shape, np.nan)
        c, p, t = self.cells.T
        ok = confident[self.rows]  # (K, 17)
        kp = keypoints[self.rows]
        points[c, p, t] = np.where(ok[..., None], kp[..., :2], np.nan)
        conf[c, p, t] = np.where(ok, kp[..., 2], 0.0)
        if noise is not None:
            sigma[c, p, t] = np.where(ok, noise[self.rows], np.nan)
        return points, conf, sigma


def _triangulate_grid(grid: _Grid, keypoints, confident, noise, camera_poses: CameraPoses,
                      settings: TriangulationSettings):
    """joints (P, T, 17, 3), valid (P, T, 17), inliers (C, P, T, 17), error and uncertainty (P, T, 17)."""
    points, conf, sigma = grid.gather(confident, keypoints, noise)
    C, P, T = len(grid.views), len(grid.persons), len(grid.frames)
    joints = np.full((P, T, NUM_JOINTS, 3), np.nan)
    valid = np.zeros((P, T, NUM_JOINTS), bool)
    inliers = np.zeros((C, P, T, NUM_JOINTS), bool)
    error = np.full((P, T, NUM_JOINTS), np.nan)
    uncertainty = np.full((P, T, NUM_JOINTS), np.nan)
    weighted = settings.weigh_by_box_scale
    kwargs = dict(method=settings.method, inlier_threshold_px=settings.inlier_threshold_px,
                  min_views=settings.min_views, inlier_threshold_sigmas=settings.inlier_threshold_sigmas if weighted else None)
    static = all(camera_poses.is_static(v) for v in grid.views)
    # Static cameras: the whole clip in one call; moving ego cameras: one call per frame.
    frames = grid.frames
    batches = [(slice(None), frames[0] if T else -1)] if static else [(slice(t, t + 1), f) for t, f in enumerate(frames)]
    for sl, frame in batches:
        cams, cols = [], []
        for c, v in enumerate(grid.views):
            try:
                cams.append(camera_poses.posed_camera(v, int(frame)))
                cols.append(c)
            except KeyError:  # an ego frame without a pose
                continue
        if len(cams) < 2 or P == 0 or T == 0:
            continue
        pts = points[cols][:, :, sl]
        shape = pts.shape[1:4]
        noise_px = sigma[cols][:, :, sl].reshape(len(cols), -1) if weighted else None
        result = triangulate(pts.reshape(len(cols), -1, 2), cams, conf[cols][:, :, sl].reshape(len(cols), -1),
                             noise_px=noise_px, **kwargs)
        joints[:, sl] = result.points3d.reshape(*shape, 3)
        valid[:, sl] = result.valid.reshape(shape)
        error[:, sl] = result.reprojection_error_px.reshape(shape)
        if weighted:
            uncertainty[:, sl] = result.uncertainty.reshape(shape)
        inl = np.zeros((C, *shape), bool)
        inl[cols] = result.inliers.reshape(len(cols), *shape)
        inliers[:, :, sl] = inl
    return joints, valid, inliers, error, uncertainty


def _swapped_rows(grid: _Grid, keypoints, confident, noise, result, camera_poses: CameraPoses) -> np.ndarray:
    """(K,) bool over ``grid.rows``: the 2D pose is left/right swapped against the 3D joints."""
    joints, valid = result[0], result[1]
    c, p, t = grid.cells.T
    projected = np.full((len(grid.rows), NUM_JOINTS, 2), np.nan)
    for view in np.unique(c):
        for frame in (np.unique(t[c == view]) if not camera_poses.is_static(grid.views[view]) else [None]):
            sel = np.flatnonzero((c == view) & ((t == frame) if frame is not None else True))
            try:
                cam = camera_poses.posed_camera(grid.views[view], int(grid.frames[t[sel[0]]]))
            except KeyError:
                continue
            X = np.where(valid[p[sel], t[sel]][..., None], joints[p[sel], t[sel]], np.nan).reshape(-1, 3)
            with np.errstate(invalid="ignore"):
                projected[sel] = np.asarray(cam.world_to_pixel(X), float).reshape(len(sel), NUM_JOINTS, 2)
    rows = grid.rows
    return mirrored_views(keypoints[rows, :, :2], confident[rows], projected, valid[p, t], noise[rows])


def inlier_ratio(poses3d: Poses3D) -> float:
    """Inlier views / observed views over the valid joints (NaN when none)."""
    observed = poses3d.observed[poses3d.valid].sum()
    return float(poses3d.inliers[poses3d.valid].sum() / observed) if observed else float("nan")


# ------------------------------------------------------------------------------ refinement


def refine_poses(poses3d: Poses3D, weights: RefinementWeights = RefinementWeights(),
                 temporal_order: int = 2, *, fps: float, weigh_by_uncertainty: bool = True) -> Poses3DRefined:
    """Eq. 1 per person over the whole clip; the data term uses the valid joints of poses_3d.
    weigh_by_uncertainty: each joint's data term weighs as its precision (``Poses3D.uncertainty_m``,
    relative to the track's median; where poses_3d has none, every valid joint weighs 1).
    fps: the clip's frame rate (``ClipManifest.fps``), for the temporal term's time derivatives.
    A track's rows (every manifest frame, ascending) are taken to be 1 / fps apart."""
    out_joints = np.full_like(poses3d.joints, np.nan)
    lengths, reports = {}, {}
    for person in np.unique(poses3d.person):
        rows = np.flatnonzero(poses3d.person == person)
        rows = rows[np.argsort(poses3d.frame[rows])]
        track = np.where(poses3d.valid[rows][..., None], poses3d.joints[rows], np.nan)
        # One BLAS thread: the solver's banded Cholesky of a few thousand unknowns runs ~30x slower
        # with OpenBLAS threads on a loaded 2-core machine (measured: 0.2 s vs 4-12 s per track).
        with threadpool_limits(limits=1, user_api="blas"):
            confidence = poses3d.valid[rows].astype(float)
            if weigh_by_uncertainty:
                confidence = _precision_weights(poses3d.uncertainty_m[rows], poses3d.valid[rows])
            result = refine_track(track, weights, confidence, fps=fps, temporal_order=temporal_order)
        out_joints[rows] = result.poses
        lengths[str(int(person))] = result.limb_lengths.tolist()
        reports[str(int(person))] = {"success": bool(result.success), "message": result.message,
                                     "num_evaluations": int(result.num_evaluations), "terms": result.terms}
    return Poses3DRefined(person=poses3d.person.copy(), frame=poses3d.frame.copy(), joints=out_joints,
                          observed=poses3d.valid.copy(), weights=dataclasses.asdict(weights),
                          temporal_order=int(temporal_order), limb_names=list(LIMB_NAMES),
                          limb_lengths=lengths, reports=reports)


def _precision_weights(uncertainty: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """(T, J) data-term weights of one track: the track's median uncertainty over each joint's,
    so a joint weighs as its precision and the typical joint 1 (the tuned weights' scale); 0
    where not valid, 1 where valid but without an uncertainty."""
    u = np.where(valid & np.isfinite(uncertainty) & (uncertainty > 0), uncertainty, np.nan)
    if not np.isfinite(u).any():
        return valid.astype(float)
    ref = np.nanmedian(u)
    return np.where(valid, np.where(np.isfinite(u), ref / u, 1.0), 0.0)


def limb_cov_per_person(joints: np.ndarray, person: np.ndarray, frame: np.ndarray) -> dict[int, np.ndarray]:
    """{person: (L,) coefficient of variation of each limb length over the clip} (NaN for a limb
    never measured)."""
    out = {}
    with warnings.catch_warnings():  # a limb without a finite length is NaN by design, not a warning
        warnings.simplefilter("ignore", RuntimeWarning)
        for p in np.unique(person):
            rows = np.flatnonzero(person == p)
            out[int(p)] = limb_length_cov(joints[rows[np.argsort(frame[rows])]], LIMB_JOINTS)
    return out


def _nan_stat(values: np.ndarray, stat) -> float:
    values = values[np.isfinite(values)]
    return float(stat(values)) if values.size else float("nan")


def refinement_statistics(poses3d: Poses3D, refined: Poses3DRefined) -> dict[str, float]:
    """Figures of a refinement against its input (NaN where there is nothing to measure).

    limb_cov_max, limb_cov_median: largest / median coefficient of variation of a limb's length
        over the clip, over every (person, limb) of the refined poses;
    limb_cov_median_before: the same median over the valid joints of poses_3d;
    change_m_mean: mean displacement (metres) of the joints poses_3d had valid."""
    before = limb_cov_per_person(np.where(poses3d.valid[..., None], poses3d.joints, np.nan),
                                 poses3d.person, poses3d.frame)
    after = limb_cov_per_person(refined.joints, refined.person, refined.frame)
    cov_after = np.concatenate(list(after.values())) if after else np.zeros(0)
    cov_before = np.concatenate(list(before.values())) if before else np.zeros(0)
    change = np.linalg.norm(refined.joints - poses3d.joints, axis=2)[poses3d.valid]
    return {
        "limb_cov_max": _nan_stat(cov_after, np.max), "limb_cov_median": _nan_stat(cov_after, np.median),
        "limb_cov_median_before": _nan_stat(cov_before, np.median), "change_m_mean": _nan_stat(change, np.mean),
    }


# ------------------------------------------------------------------------------ thumbnail

COCO_BONES = np.concatenate([LIMB_JOINTS, [[5, 7], [6, 8]]])  # limbs (arms included)


def skeleton_thumbnail(manifest: ClipManifest, poses2d: Poses2D, view: str | None = None,
                       frame: int | None = None, max_width: int = 384) -> tuple[bytes, str, int]:
    """PNG of one view and frame (default: first exo camera, middle frame) with the confident
    keypoints of the kept person-views drawn in the person's colour. Returns (png, view, frame)."""
    from eh_core.drawing import draw_box, encode_png, person_colour, thumbnail_view_image

    image, view, frame = thumbnail_view_image(manifest, view, frame)
    for i in np.flatnonzero((poses2d.view == view) & (poses2d.frame == frame)):
        colour = person_colour(int(poses2d.person[i]))
        draw_box(image, poses2d.box[i], colour, label=str(int(poses2d.person[i])), thickness=1,
                 dashed=not bool(poses2d.kept[i]))
        if not poses2d.kept[i]:
            continue
        xy, ok = poses2d.keypoints[i, :, :2], poses2d.confident[i]
        for a, b in COCO_BONES:
            if ok[a] and ok[b]:
                cv2.line(image, tuple(int(round(v)) for v in xy[a]), tuple(int(round(v)) for v in xy[b]),
                         colour, 1, cv2.LINE_AA)
        for j in np.flatnonzero(ok):
            cv2.circle(image, tuple(int(round(v)) for v in xy[j]), 2, colour, -1, cv2.LINE_AA)
    return encode_png(image, max_width), view, frame
