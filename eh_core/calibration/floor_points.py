"""Floor points: points on the floor inside the camera ring, triangulated from the ego RGB frames
and found in the exo images.

Why: the exo-only SfM's points all lie on the walls behind the opposite cameras, so the exo
poses sit in a flat valley of the rig bundle adjustment's cost. The ego RGB
frames look at the floor inside the ring and their poses are tied to metric VIO; points they
triangulate there, observed again by the exo cameras, constrain the exo poses from inside.

1. ``match_frame_pairs``: SIFT matches (Lowe ratio, OpenCV brute force) between RGB frames
   ``offset`` frames apart, on every device pair (same device too). Different times only: a
   moving person is not at one 3D point at two times, so it fails the checks below.
2. Each pair's matches are verified under the known poses (two-view triangulation: in front,
   reprojection within ``max_reprojection_px`` in both frames, angle >= ``min_angle_deg``),
   joined into tracks (union-find over (frame, keypoint)); tracks with two keypoints in one frame
   are dropped; each track is triangulated from all its rays (least-squares ray intersection) and
   kept only when every observation reprojects within the gate.
3. People: only points more than ``min_depth_below_heads_m`` below the wearers' median camera
   height are kept (floor and low objects; heads and torsos of everyone are above).
4. ``find_in_exo``: each point is projected into each exo image under its current pose; the
   keypoints within ``exo_gate_px`` are candidates; the one with the nearest descriptor (to any of
   the track's) is taken when its distance is below ``max_descriptor_distance`` and passes the
   ratio test against candidates more than 1.5 px from it (SIFT repeats a keypoint at one place
   with other orientations: those must not fail it).

Pixels are COLMAP's (centre at +0.5); the project's lenses (``ColmapLens.camera``) take -0.5.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import cv2
import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from eh_core.cameras.colmap_lens import ColmapLens
from eh_core.cameras.transforms import intersect_ray_groups, intersect_rays


@dataclasses.dataclass(frozen=True)
class FloorPointsSettings:
    """Settings of :func:`floor_points` (this project's choices, reasons in the comments)."""

    frame_offsets: tuple = (6, 12)
    """Frames apart of the matched pairs: baseline from walking (~0.2-0.5 m)."""
    ratio: float = 0.8
    """Lowe's ratio (COLMAP's matcher default)."""
    max_reprojection_px: float = 2.0
    """~4 keypoint sigmas at 256 px."""
    min_angle_deg: float = 2.0
    """Triangulation angle (COLMAP's mapper uses 1.5 deg)."""
    min_depth_below_heads_m: float = 1.0
    """Heads ~1.5 m: keeps points below ~0.5 m (floor), not people."""
    exo_gate_px: float = 3.0
    """Exo keypoint within this of the projection under the current pose."""
    max_descriptor_distance: float = 0.7 * 512
    """COLMAP's max_distance 0.7 at its uint8 descriptor scale (~512 norm)."""
    exo_ratio: float = 0.8
    """Ratio test of the nearest descriptor against the nearest other keypoint..."""
    exo_ratio_radius_px: float = 0.0
    """... within this of the projection (0: within ``exo_gate_px``). Wider than the gate, a
    keypoint near a wrong start must also beat its neighbourhood (docs/camera-poses.md)."""


@dataclasses.dataclass(frozen=True)
class PosedImage:
    """One image with features under a known pose.

    T_cam_world  (4, 4) rigid, world -> camera (a similarity's scale does not change projections)
    lens         its lens
    keypoints    (K, 2) COLMAP pixels;  descriptors (K, 128) float32 (COLMAP's uint8 scale)
    time         frame index (RGB frames; pairs are taken across times), unused for exo images
    """

    name: str
    T_cam_world: np.ndarray
    lens: ColmapLens
    keypoints: np.ndarray
    descriptors: np.ndarray
    time: int = 0


@dataclasses.dataclass(frozen=True)
class FloorPoints:
    """Triangulated points and their observations.

    points     (M, 3) world
    ego        RGB image index -> ((K,) point rows, (K, 2) COLMAP pixels)
    exo        exo image index -> ((K,) point rows, (K, 2) COLMAP pixels)
    figures    counts of the steps (pairs, verified matches, tracks, kept points, exo observations)
    """

    points: np.ndarray
    ego: dict
    exo: dict
    figures: dict


def _rays_world(image: PosedImage, lens_model, idx: np.ndarray) -> np.ndarray:
    """(K, 3) unit rays in the world of keypoints ``idx``."""
    rays = lens_model.unproject(image.keypoints[idx] - 0.5)
    return rays @ image.T_cam_world[:3, :3]  # R^T d, row-wise


def _centre(T_cam_world: np.ndarray) -> np.ndarray:
    return -T_cam_world[:3, :3].T @ T_cam_world[:3, 3]


def _project(image: PosedImage, lens_model, X: np.ndarray) -> np.ndarray:
    """(N, 3) world -> (N, 2) COLMAP pixels (NaN behind or outside the model)."""
    Xc = X @ image.T_cam_world[:3, :3].T + image.T_cam_world[:3, 3]
    return lens_model.project(Xc) + 0.5


def match_frame_pairs(images: Sequence[PosedImage], offsets: Sequence[int], ratio: float) -> list:
    """(i, j, (K, 2) keypoint indices) of ratio-test matches between images whose ``time``
    differs by one of ``offsets`` (every ordered pair once, i < j in list order)."""
    matcher = cv2.BFMatcher(cv2.NORM_L2)
    by_time: dict[int, list[int]] = {}
    for i, im in enumerate(images):
        by_time.setdefault(int(im.time), []).append(i)
    out = []
    for i, im in enumerate(images):
        if len(im.descriptors) < 2:
            continue
        for off in offsets:
            for j in by_time.get(int(im.time) + int(off), []):
                if len(images[j].descriptors) < 2:
                    continue
                knn = matcher.knnMatch(im.descriptors, images[j].descriptors, k=2)
                pairs = [(m[0].queryIdx, m[0].trainIdx) for m in knn
                         if len(m) == 2 and m[0].distance < ratio * m[1].distance]
                if pairs:
                    out.append((i, j, np.array(pairs, dtype=np.int64)))
    return out


def _verify_pair(a: PosedImage, b: PosedImage, la, lb, rays_a, rays_b, pairs: np.ndarray,
                 config: FloorPointsSettings) -> np.ndarray:
    """(K,) bool: matches that triangulate in front of both, within the gate, with enough angle."""
    ra, rb = rays_a[pairs[:, 0]], rays_b[pairs[:, 1]]
    ca, cb = _centre(a.T_cam_world), _centre(b.T_cam_world)
    ok = np.all(np.isfinite(ra), axis=1) & np.all(np.isfinite(rb), axis=1)
    ra, rb = np.where(ok[:, None], ra, [0, 0, 1]), np.where(ok[:, None], rb, [0, 0, 1])
    X = intersect_rays(np.stack([np.broadcast_to(ca, ra.shape), np.broadcast_to(cb, rb.shape)], 1),
                        np.stack([ra, rb], 1))
    angle = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", ra, rb), -1, 1)))
    ea = np.linalg.norm(_project(a, la, X) - a.keypoints[pairs[:, 0]], axis=1)
    eb = np.linalg.norm(_project(b, lb, X) - b.keypoints[pairs[:, 1]], axis=1)
    with np.errstate(invalid="ignore"):
        return ok & (angle >= config.min_angle_deg) & (ea < config.max_reprojection_px) & (eb < config.max_reprojection_px)


def _tracks(edges: list, sizes: Sequence[int]) -> list:
    """Union-find over (image, keypoint) nodes -> tracks as (V, 2) [image, keypoint] arrays,
    sorted; tracks with two keypoints of one image are dropped (an ambiguous match)."""
    offsets = np.r_[0, np.cumsum(sizes)]
    if not edges:
        return []
    u = np.concatenate([offsets[i] + p[:, 0] for i, _, p in edges])
    v = np.concatenate([offsets[j] + p[:, 1] for _, j, p in edges])
    n = int(offsets[-1])
    graph = coo_matrix((np.ones(len(u), np.int8), (u, v)), shape=(n, n))
    _, label = connected_components(graph, directed=False)
    used = np.unique(np.r_[u, v])
    image_of = np.searchsorted(offsets, used, side="right") - 1
    order = np.lexsort((used, label[used]))
    used, image_of, lab = used[order], image_of[order], label[used][order]
    tracks = []
    for group in np.split(np.arange(len(used)), np.flatnonzero(np.diff(lab)) + 1):
        ims = image_of[group]
        if len(group) >= 2 and len(np.unique(ims)) == len(ims):
            tracks.append(np.c_[ims, used[group] - offsets[ims]])
    return tracks


def _triangulate_tracks(images, lenses, rays, tracks, config):
    """(M, 3) points and the kept tracks: every observation within the gate, and the widest angle
    between a ray and the track's first ray >= the minimum. ``rays``: per image, (K, 3) world rays
    of its keypoints. All tracks at once (one projection per image)."""
    if not tracks:
        return np.zeros((0, 3)), []
    tid = np.concatenate([np.full(len(t), n) for n, t in enumerate(tracks)])
    img, kp = np.concatenate(tracks).T
    d = np.concatenate(rays)[np.r_[0, np.cumsum([len(r) for r in rays])][img] + kp]
    centres = np.array([_centre(im.T_cam_world) for im in images])[img]
    X = intersect_ray_groups(centres, d, tid, len(tracks))
    err = np.full(len(tid), np.inf)
    for i in np.unique(img):
        at = np.flatnonzero(img == i)
        err[at] = np.linalg.norm(_project(images[i], lenses[i], X[tid[at]]) - images[i].keypoints[kp[at]], axis=1)
    worst = np.zeros(len(tracks))
    np.maximum.at(worst, tid, np.nan_to_num(err, nan=np.inf))
    first = np.r_[0, np.cumsum([len(t) for t in tracks])[:-1]]
    cosine = np.full(len(tracks), 1.0)
    np.minimum.at(cosine, tid, np.einsum("ij,ij->i", d, d[first[tid]]))
    ok = (worst < config.max_reprojection_px) & (np.degrees(np.arccos(np.clip(cosine, -1, 1))) >= config.min_angle_deg)
    return X[ok], [t for t, k in zip(tracks, ok) if k]


def find_in_exo(points: np.ndarray, descriptors: Sequence[np.ndarray], exo: Sequence[PosedImage],
                config: FloorPointsSettings = FloorPointsSettings()) -> dict:
    """Exo image index -> ((K,) point rows, (K, 2) COLMAP pixels) of the points found there.

    ``descriptors``: per point, (V, 128) descriptors of its RGB observations. Guided by the
    projection under the exo image's current pose (``exo_gate_px``), then by descriptor."""
    out = {}
    for e, image in enumerate(exo):
        if len(image.keypoints) == 0 or len(points) == 0:
            continue
        lens = image.lens.camera()
        uv = _project(image, lens, points)
        inside = np.all(np.isfinite(uv), axis=1) & lens.is_in_image(uv - 0.5)
        tree = cKDTree(image.keypoints)
        rows, found, keys, dists = [], [], [], []
        for p in np.flatnonzero(inside):
            near = tree.query_ball_point(uv[p], max(config.exo_gate_px, config.exo_ratio_radius_px))
            if not near:
                continue
            near = np.array(sorted(near))
            inside_gate = np.linalg.norm(image.keypoints[near] - uv[p], axis=1) <= config.exo_gate_px
            if not inside_gate.any():
                continue
            d_all = np.sqrt(np.maximum(((image.descriptors[near][:, None, :] - descriptors[p][None]) ** 2).sum(-1),
                                       0)).min(1)
            cand = near[inside_gate]
            d = d_all[inside_gate]
            best = int(np.argmin(d))
            if d[best] >= config.max_descriptor_distance:
                continue
            others = np.linalg.norm(image.keypoints[near] - image.keypoints[cand[best]], axis=1) > 1.5
            if config.exo_ratio_radius_px <= 0:
                others &= inside_gate
            if others.any() and d[best] >= config.exo_ratio * d_all[others].min():
                continue
            rows.append(p)
            found.append(image.keypoints[cand[best]])
            keys.append(cand[best])
            dists.append(d[best])
        if rows:
            # One point per exo keypoint (the nearest descriptor): a floor point split into several
            # tracks must not count its exo observation several times.
            order = np.lexsort((np.array(dists), np.array(keys)))
            first = order[np.r_[True, np.diff(np.array(keys)[order]) != 0]]
            first.sort()
            out[e] = (np.array(rows, dtype=np.int64)[first], np.array(found, dtype=np.float64).reshape(-1, 2)[first])
    return out


def floor_points(rgb: Sequence[PosedImage], exo: Sequence[PosedImage],
                 config: FloorPointsSettings = FloorPointsSettings(), pairs: list | None = None) -> FloorPoints:
    """Points triangulated from ``rgb`` frames (posed, e.g. by the rig BA) below the wearers'
    heads, with their observations in the RGB frames and in the ``exo`` images (module docstring).
    Only points found in at least one exo image are returned (the others do not constrain them).

    ``pairs``: ``match_frame_pairs(rgb, config.frame_offsets, config.ratio)`` when the caller has
    it already (it reads the descriptors only, so it does not change when the poses do)."""
    lenses = [im.lens.camera() for im in rgb]
    rays = [_rays_world(im, lens, np.arange(len(im.keypoints))) for im, lens in zip(rgb, lenses)]
    if pairs is None:
        pairs = match_frame_pairs(rgb, config.frame_offsets, config.ratio)
    edges = []
    for i, j, p in pairs:
        keep = _verify_pair(rgb[i], rgb[j], lenses[i], lenses[j], rays[i], rays[j], p, config)
        if keep.any():
            edges.append((i, j, p[keep]))
    tracks = _tracks(edges, [len(im.keypoints) for im in rgb])
    X, tracks = _triangulate_tracks(rgb, lenses, rays, tracks, config)
    head_z = np.median([_centre(im.T_cam_world)[2] for im in rgb]) if rgb else 0.0
    low = X[:, 2] < head_z - config.min_depth_below_heads_m
    X, tracks = X[low], [t for t, k in zip(tracks, low) if k]
    descriptors = [np.stack([rgb[i].descriptors[k] for i, k in t]) for t in tracks]
    exo_obs = find_in_exo(X, descriptors, exo, config)
    seen = np.zeros(len(X), bool)
    for rows, _ in exo_obs.values():
        seen[rows] = True
    new_row = np.cumsum(seen) - 1
    ego: dict = {}
    for p in np.flatnonzero(seen):
        for i, k in tracks[p]:
            ego.setdefault(int(i), []).append((new_row[p], *rgb[i].keypoints[k]))
    ego = {i: (np.array(v)[:, 0].astype(np.int64), np.array(v)[:, 1:]) for i, v in sorted(ego.items())}
    exo_obs = {e: (new_row[rows], uv) for e, (rows, uv) in exo_obs.items()}
    figures = {"pairs": len(pairs), "verified_matches": int(sum(len(p) for _, _, p in edges)),
               "tracks": len(low), "low_points": int(low.sum()), "points": int(seen.sum()),
               "exo_observations": int(sum(len(r) for r, _ in exo_obs.values())),
               "ego_observations": int(sum(len(r) for r, _ in ego.values()))}
    return FloorPoints(X[seen], ego, exo_obs, figures)
