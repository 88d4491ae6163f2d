"""Person cylinders of an exo-only capture (no wearers) from person detections alone.

With Aria wearers the cylinder stands under the device (``eh_core.cylinders``). Without them,
people are found across the calibrated static views: each detection gives the ray through the
middle of its box (the body's centre) and through the middle of its top edge. Per frame, the
best-supported group first (``_group_frame``: the most views whose centre rays pass within
``max_distance_m / 2`` of one point, one detection per view) is a person, while it has at least
``min_views`` views. Its cylinder stands on the centre dropped onto the ground
plane, as high as the median height at which the top rays pass over that spot (the box top:
head top plus the box margin). Identities over frames: Hungarian matching of the positions to
each person's last one (``max_step_m``). Cheap, and right for people apart on the floor; two
people whose centres are closer than about ``max_distance_m / 2`` seen from every view merge
into one (docs/boxes.md, "Exo-only captures"). The box bottom is not used for the feet: the
box margin below the ankles moves its ground hit towards the camera by ~0.3 m at these
distances, so views disagree.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.optimize import linear_sum_assignment

from eh_core.camera_poses import CameraPoses
from eh_core.capture.estimates import Detections
from eh_core.cylinders import DEFAULT_HEIGHT_FACTOR, DEFAULT_RADIUS_M, Cylinders


@dataclasses.dataclass(frozen=True)
class ExoPersonSettings:
    radius_m: float = DEFAULT_RADIUS_M  # official cfg.BBOX.ROI_CYLINDER_RADIUS
    height_factor: float = DEFAULT_HEIGHT_FACTOR  # the head is the top / this (as for wearers)
    min_score: float = 0.5  # detections below are ignored (the BlazePose presence gate)
    max_distance_m: float = 0.6  # a view's centre ray joins a person within half of this (2 x radius: this project)
    min_views: int = 2  # a person must be seen by two views (one view cannot place it in 3D)
    max_step_m: float = 0.5  # a person moves less per frame apart (this project: 30 m/s at 60 fps is a bound)
    min_height_m: float = 0.5  # box tops lower than this above the feet are not a standing / sitting person
    max_height_m: float = 2.6  # nor higher than this (a wrong grouping of two people's boxes)


def _height_above(feet: np.ndarray, origins: np.ndarray, directions: np.ndarray, up: np.ndarray) -> np.ndarray:
    """(N,) height along ``up`` above ``feet`` (N, 3) of the point of the vertical line through
    ``feet`` closest to each ray (N rays: the box top seen from the camera)."""
    w0 = origins - feet
    b = np.einsum("ij,j->i", directions, up)
    d = np.einsum("ij,ij->i", directions, w0)
    e = w0 @ up
    with np.errstate(divide="ignore", invalid="ignore"):
        return (e - b * d) / (1.0 - b * b)  # lines feet + s up and o + t dir, |dir| = |up| = 1


def _closest_point(origins: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """(3,) least-squares point nearest to the rays (K >= 2, unit directions)."""
    eye = np.eye(3)
    A = sum(eye - np.outer(d, d) for d in directions)
    b = sum((eye - np.outer(d, d)) @ o for o, d in zip(origins, directions))
    return np.linalg.lstsq(A, b, rcond=None)[0]


def _ray_distance(point: np.ndarray, origin: np.ndarray, direction: np.ndarray) -> float:
    """Distance of ``point`` from the ray; inf when the point is behind the camera."""
    w = point - origin
    s = float(w @ direction)
    return float(np.linalg.norm(w - s * direction)) if s > 0 else float("inf")


def lift_detections(detections: Detections, poses: CameraPoses, min_score: float = 0.5):
    """The rays of every detection in a static view: through the middle of its box and through
    the middle of its top edge.

    Returns (rows (M,) indices into ``detections``, origins (M, 3), centre directions (M, 3),
    top directions (M, 3)); detections of views without a static pose, or whose pixels the lens
    cannot unproject, are left out."""
    rows_out, o_out, c_out, t_out = [], [], [], []
    for view in np.unique(detections.view):
        if not poses.is_static(str(view)):
            continue
        rows = np.flatnonzero((detections.view == view) & (detections.score >= min_score))
        if not rows.size:
            continue
        camera = poses.posed_camera(str(view), -1)
        box = detections.box[rows].astype(np.float64)
        mid = (box[:, 0] + box[:, 2]) / 2
        o, d_centre = camera.pixel_to_ray(np.stack([mid, (box[:, 1] + box[:, 3]) / 2], axis=1))
        _, d_top = camera.pixel_to_ray(np.stack([mid, box[:, 1]], axis=1))
        ok = np.isfinite(d_centre).all(axis=1) & np.isfinite(d_top).all(axis=1)
        rows_out.append(rows[ok]), o_out.append(o[ok]), c_out.append(d_centre[ok]), t_out.append(d_top[ok])
    if not rows_out:
        z = np.zeros((0, 3))
        return np.zeros(0, np.int64), z, z, z
    return tuple(np.concatenate(a) for a in (rows_out, o_out, c_out, t_out))


def _group_frame(views: np.ndarray, scores: np.ndarray, origins: np.ndarray, dirs: np.ndarray,
                 s: ExoPersonSettings) -> list[tuple[np.ndarray, np.ndarray]]:
    """(member indices, 3D body centre) of each person in one frame's detections.

    Every pair of detections in two views whose centre rays pass within ``max_distance_m / 2``
    of their midpoint proposes a centre; each other view adds its detection whose ray passes
    nearest that centre, within the same gate. The proposal with the most views (then the
    smallest ray distances) is a person; its detections are removed and the search repeats.
    Taking the best-supported proposal first matters with several people: two rays from two
    cameras nearly always pass close somewhere (a ghost of two people), four rays rarely do."""
    gate = s.max_distance_m / 2
    free = np.ones(len(views), dtype=bool)
    out = []
    while True:
        best = None
        idx = np.flatnonzero(free)
        for a in range(len(idx)):
            for b in range(a + 1, len(idx)):
                i, j = idx[a], idx[b]
                if views[i] == views[j]:
                    continue
                centre = _closest_point(origins[[i, j]], dirs[[i, j]])
                if max(_ray_distance(centre, origins[k], dirs[k]) for k in (i, j)) > gate:
                    continue
                members = [i, j]
                for view in set(views[idx]) - {views[i], views[j]}:
                    cand = idx[views[idx] == view]
                    dist = [_ray_distance(centre, origins[k], dirs[k]) for k in cand]
                    if min(dist) <= gate:
                        members.append(cand[int(np.argmin(dist))])
                members = np.array(members)
                centre = _closest_point(origins[members], dirs[members])
                spread = float(np.mean([_ray_distance(centre, origins[k], dirs[k]) for k in members]))
                key = (len(members), -spread, float(scores[members].sum()))
                if best is None or key > best[0]:
                    best = (key, members, centre)
        if best is None or best[0][0] < s.min_views:
            return out
        out.append((best[1], best[2]))
        free[best[1]] = False


def exo_person_cylinders(detections: Detections, poses: CameraPoses,
                         settings: ExoPersonSettings = ExoPersonSettings()) -> Cylinders:
    """One cylinder per person found across the static views per frame (module docstring);
    ``device`` is ``""`` (nobody wears glasses), ``source`` the CameraPoses source."""
    s = settings
    rows, origins, d_centre, d_top = lift_detections(detections, poses, s.min_score)
    views = np.asarray(detections.view)[rows]
    scores = np.asarray(detections.score, dtype=np.float64)[rows]
    frames = np.asarray(detections.frame)[rows]
    normal, offset = poses.ground_plane
    up = np.asarray(normal, dtype=np.float64)
    out = {k: [] for k in ("person", "frame", "bottom", "height")}
    last: dict[int, tuple] = {}  # person id -> (position, frame) where last seen
    next_id = 0
    for frame in np.unique(frames):
        idx = np.flatnonzero(frames == frame)
        found = []
        for members, centre in _group_frame(views[idx], scores[idx], origins[idx], d_centre[idx], s):
            feet = centre - (centre @ up + offset) * up  # the body centre dropped onto the ground
            m = idx[members]
            top = float(np.median(_height_above(np.tile(feet, (len(m), 1)), origins[m], d_top[m], up)))
            if s.min_height_m <= top <= s.max_height_m:
                found.append((feet, top))
        if not found:
            continue
        centres = np.array([f for f, _ in found])
        ids = [-1] * len(found)
        known = sorted(last)
        if known:
            cost = np.linalg.norm(centres[:, None, :] - np.array([last[k][0] for k in known])[None], axis=2)
            gate = s.max_step_m * np.maximum(1, frame - np.array([last[k][1] for k in known]))  # frames apart
            for r, c in zip(*linear_sum_assignment(cost)):
                if cost[r, c] <= gate[c]:
                    ids[r] = known[c]
        for g, pid in enumerate(ids):
            if pid < 0:
                pid = ids[g] = next_id
            next_id = max(next_id, pid + 1)
            last[pid] = (centres[g], int(frame))
            out["person"].append(pid), out["frame"].append(int(frame))
            out["bottom"].append(centres[g]), out["height"].append(found[g][1])
    n = len(out["person"])
    bottom = np.asarray(out["bottom"], dtype=np.float64).reshape(n, 3)
    heights = np.asarray(out["height"], dtype=np.float64)
    axis = np.tile(up, (n, 1))
    order = np.lexsort((np.asarray(out["frame"]), np.asarray(out["person"]))) if n else np.zeros(0, np.int64)
    return Cylinders(
        person=np.asarray(out["person"], dtype=np.int64)[order],
        device=np.full(n, "", dtype=str),
        frame=np.asarray(out["frame"], dtype=np.int64)[order],
        center_bottom=bottom[order],
        axis=axis[order],
        radius=np.full(n, s.radius_m),
        height=heights[order],
        head=(bottom + axis * (heights / s.height_factor)[:, None])[order],
        radius_m=s.radius_m,
        height_factor=s.height_factor,
        source=poses.source,
    )
