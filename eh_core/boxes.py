"""2D person boxes with identities: cylinders projected into every view, refined by a person
detector (paper sec. 3, "BBox, Identity Association").

``propose_boxes`` samples each cylinder's surface, maps the samples through the view's own lens
(``PosedCamera.world_to_pixel``; NaN behind the camera / outside the field of view), takes their
bounding box and clips it to the image; few samples in the image -> interior samples are added.
Boxes too small (area ratio) or of implausible aspect are dropped, a wearer is never boxed in
their own glasses' views, and depth order gives each box the fraction hidden by nearer boxes.
``refine_boxes`` replaces each proposal by its Hungarian-matched detection (IoU >= ``min_iou``;
the cost also weighs the boxes' bottom edges, which separate people one behind another);
unmatched proposals are kept with ``matched = False``. Person id = wearer id throughout, so ids
are consistent across views and time by construction.

Boxes are ``[x0, y0, x1, y1]`` in project pixels (pixel (0, 0) is the centre of the top-left
pixel, so an image spans ``[-0.5, W - 0.5] x [-0.5, H - 0.5]``).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.optimize import linear_sum_assignment

from eh_core.camera_poses import CameraPoses
from eh_core.capture.estimates import Detections
from eh_core.capture.manifest import ClipManifest
from eh_core.cylinders import Cylinders, cylinder_samples
from eh_core.metrics.boxes import box_iou_xyxy
from eh_core.products import Product


@dataclasses.dataclass(frozen=True)
class BoxSettings:
    """Proposal filters and refinement; defaults from the paper / official EgoHumans code."""

    min_area_ratio_exo: float = 0.001  # box area / image area below this: dropped (exo views)
    min_area_ratio_ego: float = 0.005  # the same for ego views (wide fisheye: people are small)
    max_aspect: float = 6.0  # longer side / shorter side above this: a sliver, dropped
    min_points_in_image: int = 12  # fewer surface samples in the image -> add interior samples
    min_iou: float = 0.1  # Hungarian pairs below this IoU are not matched
    occlusion_grid: int = 12  # occlusion ratio sampled on a grid x grid of box points
    max_occlusion: float = 0.9  # unmatched proposals hidden more than this are not visible
    min_in_image: float = 0.5  # unmatched proposals with less of the cylinder in the image: not visible
    bottom_weight: float = 2.0  # refinement cost: IoU - this x |bottom edge difference| / proposal height
    temporal_weight: float = 1.0  # refinement cost: + this x IoU with the person's box one frame before
    depth_order: bool = False  # match a proposal by its part not hidden by nearer proposals (off: measured worse, docs/boxes.md)
    head_weight: float = 1.0  # refinement cost: - this x distance of the wearer's glasses' projection outside the detection / proposal size


@dataclasses.dataclass(frozen=True)
class Boxes2D(Product):
    """One row per (view, frame, person) (N rows).

    Columns:
        view, frame, person   (N,) str / int / int   person = wearer id
        x1, y1, x2, y2        (N,) f8  the box (refined if matched, else the proposal), pixels
        proposal              (N, 4) f8 the clipped cylinder projection ``[x0, y0, x1, y1]``
        score                 (N,) f8  the matched detection's confidence, 0 when unmatched
        detection_score       (N,) f8  the same, NaN when unmatched
        match_iou             (N,) f8  IoU proposal (its visible part with depth_order) <-> matched detection, NaN when unmatched
        source                (N,) str ``"refined"`` or ``"proposal"``
        matched               (N,) bool
        depth                 (N,) f8  camera centre -> cylinder centre, metres
        occlusion             (N,) f8  fraction of the proposal covered by nearer proposals
        in_image              (N,) f8  fraction of the cylinder's projected samples inside the image
        head                  (N, 2) f8 the wearer's glasses (the cylinder's head point) in the view,
                                        pixels; NaN for a person without glasses (exo-only
                                        captures) or where it does not project
        visible               (N,) bool matched, or (occluded at most ``max_occlusion`` and at
                                        least ``min_in_image`` in the image): an unconfirmed,
                                        mostly hidden or cut-off amodal proposal is kept but
                                        not offered as a visible person box
    Attributes:
        detector   the detections' source ("" before refinement)
        settings   BoxSettings as a dict
    """

    SCHEMA_VERSION = 2

    view: np.ndarray
    frame: np.ndarray
    person: np.ndarray
    x1: np.ndarray
    y1: np.ndarray
    x2: np.ndarray
    y2: np.ndarray
    proposal: np.ndarray
    score: np.ndarray
    detection_score: np.ndarray
    match_iou: np.ndarray
    source: np.ndarray
    matched: np.ndarray
    depth: np.ndarray
    occlusion: np.ndarray
    in_image: np.ndarray
    visible: np.ndarray
    head: np.ndarray
    detector: str
    settings: dict

    @property
    def boxes(self) -> np.ndarray:
        """(N, 4) ``[x1, y1, x2, y2]``."""
        return np.stack([self.x1, self.y1, self.x2, self.y2], axis=1).reshape(-1, 4)

    def select(self, rows: np.ndarray) -> Boxes2D:
        cols = {f.name: getattr(self, f.name)[rows] for f in dataclasses.fields(self)
                if isinstance(getattr(self, f.name), np.ndarray)}
        return dataclasses.replace(self, **cols)


# ------------------------------------------------------------------------------ proposals


def project_box(points_px: np.ndarray, width: int, height: int) -> tuple[np.ndarray, int]:
    """(S, 2) projected samples (NaN allowed) -> (clipped box (4,) or NaN, samples in the image);
    the box spans every finite sample (those outside the image too) before clipping."""
    finite = np.all(np.isfinite(points_px), axis=1)
    pts = points_px[finite]
    if len(pts) == 0:
        return np.full(4, np.nan), 0
    inside = int(np.count_nonzero((pts[:, 0] >= -0.5) & (pts[:, 0] <= width - 0.5)
                                  & (pts[:, 1] >= -0.5) & (pts[:, 1] <= height - 0.5)))
    box = np.concatenate([pts.min(axis=0), pts.max(axis=0)])
    box[0::2] = np.clip(box[0::2], -0.5, width - 0.5)
    box[1::2] = np.clip(box[1::2], -0.5, height - 0.5)
    return box, inside


def _lattice_covered(boxes: np.ndarray, depth: np.ndarray, i: int, grid: int):
    """(px, py, covered) of box ``i``'s ``grid x grid`` lattice (cell centres, (grid^2,) each) and
    whether a nearer box covers each point; None when no box is nearer."""
    nearer = boxes[depth < depth[i]]
    if len(nearer) == 0:
        return None
    t = (np.arange(grid) + 0.5) / grid
    x = boxes[i, 0] + t * (boxes[i, 2] - boxes[i, 0])
    y = boxes[i, 1] + t * (boxes[i, 3] - boxes[i, 1])
    px, py = (a.ravel() for a in np.meshgrid(x, y))
    covered = ((px[:, None] >= nearer[None, :, 0]) & (px[:, None] <= nearer[None, :, 2])
               & (py[:, None] >= nearer[None, :, 1]) & (py[:, None] <= nearer[None, :, 3])).any(axis=1)
    return px, py, covered


def occlusion_ratios(boxes: np.ndarray, depth: np.ndarray, grid: int = 12) -> np.ndarray:
    """(K, 4) boxes of one image, (K,) depths -> (K,) fraction of each box covered by the union of
    the nearer boxes (sampled on a ``grid x grid`` lattice of each box; exact areas of a union of
    rectangles are not worth writing by hand for a 1/grid^2 resolution)."""
    out = np.zeros(len(boxes))
    for i in range(len(boxes)):
        lattice = _lattice_covered(boxes, depth, i, grid)
        if lattice is not None:
            out[i] = lattice[2].mean()
    return out


def visible_parts(boxes: np.ndarray, depth: np.ndarray, grid: int = 12) -> np.ndarray:
    """(K, 4) boxes of one image, (K,) depths -> (K, 4) the box of each one's part that no nearer
    box covers (the bounding box of its uncovered points on a ``grid x grid`` lattice, as
    :func:`occlusion_ratios`); a box covered entirely is returned whole. A detector sees a person
    partly behind another as that visible part (its box is modal), so this, not the amodal
    proposal, is what its detection should be compared with."""
    out = np.asarray(boxes, dtype=np.float64).copy()
    for i in range(len(out)):
        lattice = _lattice_covered(boxes, depth, i, grid)
        if lattice is None or lattice[2].all() or not lattice[2].any():
            continue
        px, py, covered = lattice
        half_x, half_y = (boxes[i, 2] - boxes[i, 0]) / (2 * grid), (boxes[i, 3] - boxes[i, 1]) / (2 * grid)
        free_x, free_y = px[~covered], py[~covered]  # lattice points are cell centres: extend by half a cell
        out[i] = [max(boxes[i, 0], free_x.min() - half_x), max(boxes[i, 1], free_y.min() - half_y),
                  min(boxes[i, 2], free_x.max() + half_x), min(boxes[i, 3], free_y.max() + half_y)]
    return out


def propose_boxes(cylinders: Cylinders, poses: CameraPoses, manifest: ClipManifest,
                  settings: BoxSettings | None = None) -> Boxes2D:
    """Project every cylinder into every view of ``manifest`` at every frame both have."""
    s = settings or BoxSettings()
    surface = cylinder_samples(cylinders.center_bottom, cylinders.axis, cylinders.radius, cylinders.height)
    inner = cylinder_samples(cylinders.center_bottom, cylinders.axis, cylinders.radius, cylinders.height,
                             interior=True)
    centre = cylinders.center_bottom + cylinders.axis * cylinders.height[:, None] / 2
    rows: dict[str, list] = {k: [] for k in ("view", "frame", "person", "box", "depth", "occlusion", "in_image", "head")}
    frames = sorted(set(np.asarray(cylinders.frame).tolist()) & {int(f) for f in manifest.frames})
    for view, device, kind, width, height in zip(manifest.view, manifest.device, manifest.kind,
                                                 manifest.width, manifest.height):
        view, width, height = str(view), int(width), int(height)
        min_area = (s.min_area_ratio_exo if kind == "exo" else s.min_area_ratio_ego) * width * height
        for frame in frames:
            try:
                camera = poses.posed_camera(view, frame)
            except KeyError:  # the view has no pose at this frame (e.g. an unregistered ego frame)
                continue
            if (camera.width, camera.height) != (width, height):
                raise ValueError(
                    f"boxes_2d: {view} is {width}x{height} in the manifest but {camera.width}x"
                    f"{camera.height} in camera_poses"
                )
            idx = cylinders.at_frame(frame)
            idx = idx[cylinders.device[idx] != device]  # never box a wearer in their own glasses
            if len(idx) == 0:
                continue
            px_surface = camera.world_to_pixel(surface[idx])  # (K, S, 2)
            boxes, keep, fractions = [], [], []
            for j, k in enumerate(idx):
                box, inside = project_box(px_surface[j], width, height)
                fractions_of = len(px_surface[j])
                if inside < s.min_points_in_image:
                    samples = np.concatenate([px_surface[j], camera.world_to_pixel(inner[k])])
                    box, inside = project_box(samples, width, height)
                    fractions_of = len(samples)
                if inside == 0:
                    continue
                w, h = box[2] - box[0], box[3] - box[1]
                if w * h < min_area or max(w, h) > s.max_aspect * max(min(w, h), 1e-9):
                    continue
                boxes.append(box)
                keep.append(k)
                fractions.append(inside / fractions_of)
            if not keep:
                continue
            keep_arr = np.asarray(keep)
            boxes_arr = np.asarray(boxes)
            depth = np.linalg.norm(centre[keep_arr] - camera.center, axis=1)
            rows["view"] += [view] * len(keep)
            rows["frame"] += [frame] * len(keep)
            rows["person"].append(cylinders.person[keep_arr])
            rows["box"].append(boxes_arr)
            rows["depth"].append(depth)
            rows["occlusion"].append(occlusion_ratios(boxes_arr, depth, s.occlusion_grid))
            rows["in_image"].append(np.asarray(fractions))
            glasses = np.where((cylinders.device[keep_arr] != "")[:, None], cylinders.head[keep_arr], np.nan)
            with np.errstate(invalid="ignore"):
                rows["head"].append(np.asarray(camera.world_to_pixel(glasses), dtype=np.float64).reshape(-1, 2))
    n = len(rows["view"])
    box = np.concatenate(rows["box"]) if n else np.zeros((0, 4))
    occlusion = np.concatenate(rows["occlusion"]) if n else np.zeros(0)
    in_image = np.concatenate(rows["in_image"]) if n else np.zeros(0)
    nan = np.full(n, np.nan)
    return Boxes2D(
        view=np.array(rows["view"], dtype=str), frame=np.array(rows["frame"], dtype=np.int64),
        person=np.concatenate(rows["person"]).astype(np.int64) if n else np.zeros(0, np.int64),
        x1=box[:, 0].copy(), y1=box[:, 1].copy(), x2=box[:, 2].copy(), y2=box[:, 3].copy(),
        proposal=box, score=np.zeros(n), detection_score=nan, match_iou=nan.copy(),
        source=np.full(n, "proposal", dtype=object).astype(str), matched=np.zeros(n, bool),
        depth=np.concatenate(rows["depth"]) if n else np.zeros(0), occlusion=occlusion,
        in_image=in_image, visible=(occlusion <= s.max_occlusion) & (in_image >= s.min_in_image),
        head=np.concatenate(rows["head"]) if n else np.zeros((0, 2)), detector="", settings=dataclasses.asdict(s),
    )


# ------------------------------------------------------------------------------ refinement


def distance_outside(points: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """(N, M) distance (pixels) of points (N, 2) outside boxes (M, 4) ``[x0, y0, x1, y1]``: 0 inside,
    NaN for a NaN point."""
    dx = np.maximum(np.maximum(boxes[None, :, 0] - points[:, None, 0], points[:, None, 0] - boxes[None, :, 2]), 0.0)
    dy = np.maximum(np.maximum(boxes[None, :, 1] - points[:, None, 1], points[:, None, 1] - boxes[None, :, 3]), 0.0)
    return np.hypot(dx, dy)


def match_boxes(a: np.ndarray, b: np.ndarray, min_iou: float, bottom_weight: float = 0.0,
                previous: np.ndarray | None = None, temporal_weight: float = 0.0,
                heads: np.ndarray | None = None, head_weight: float = 0.0,
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Hungarian matching of (N, 4) and (M, 4) boxes maximizing total IoU; pairs below
    ``min_iou`` are dropped. Returns (rows into a, rows into b, their IoUs).

    ``bottom_weight`` > 0 maximizes ``IoU - bottom_weight * |y1_a - y1_b| / height_a`` instead
    (bottom edges ``y1``, ``a``'s heights; the gate stays on IoU): see ``refine_boxes``.
    ``previous`` (N, 4): the box each row of ``a`` had one frame before (NaN rows: none); adds
    ``temporal_weight * IoU(previous_a, b)`` to the score (the gate stays on IoU with ``a``).
    ``heads`` (N, 2): a point each row of ``a`` must lie in (NaN: none); subtracts ``head_weight x``
    its distance outside ``b`` over ``a``'s size (``sqrt(area)``) from the score.
    """
    if len(a) == 0 or len(b) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0)
    iou = box_iou_xyxy(a, b)
    score = iou
    if bottom_weight:
        height = np.maximum(a[:, 3] - a[:, 1], 1.0)
        score = iou - bottom_weight * np.abs(a[:, 3, None] - b[None, :, 3]) / height[:, None]
    if temporal_weight and previous is not None:
        known = np.isfinite(previous).all(axis=1)
        if known.any():
            carried = np.zeros_like(iou)
            carried[known] = box_iou_xyxy(previous[known], b)
            score = score + temporal_weight * carried
    if head_weight and heads is not None:
        size = np.sqrt(np.maximum((a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1]), 1.0))
        score = score - head_weight * np.nan_to_num(distance_outside(heads, b), nan=0.0) / size[:, None]
    ri, ci = linear_sum_assignment(score, maximize=True)
    ok = iou[ri, ci] >= min_iou
    return ri[ok], ci[ok], iou[ri[ok], ci[ok]]


def refine_boxes(proposals: Boxes2D, detections: Detections, min_iou: float = 0.1,
                 bottom_weight: float = BoxSettings.bottom_weight,
                 temporal_weight: float = BoxSettings.temporal_weight,
                 depth_order: bool = BoxSettings.depth_order,
                 head_weight: float = BoxSettings.head_weight) -> Boxes2D:
    """Replace each proposal by its Hungarian-matched detection of the same view and frame
    (pairs >= ``min_iou``); a matched proposal is always visible.

    Identity over time: views are matched frame after frame, and a person whose proposal was
    matched in the view's previous frame scores each detection also by ``temporal_weight`` x its
    IoU with that matched detection. At 20 fps a person's detection moves a few pixels between
    frames while the cylinder proposal is off by its modelling error (axis through the head,
    fixed radius), so where two people's proposals overlap, the detection that continues a
    person's box from the frame before keeps that person; the proposal term still decides when
    the geometry disagrees (a person re-entering, a detection far from its predecessor). 0 is
    per-frame matching (docs/boxes.md).

    The assignment maximizes total ``IoU - bottom_weight * |bottom edge difference| / proposal
    height`` (``match_boxes``). Two people one behind the other give near-identical IoUs with both
    detections (the cylinder's axis runs through the head, so a leaning runner's proposal is a
    few pixels off sideways), but their feet stand at different image heights: the bottom edge is
    the cylinder's contact with the ground plane, the best-placed part of the proposal. 0 is plain
    IoU (the official code). On tagging_s01 plain IoU swaps 18 of ~1450 pairs in such views (id
    accuracy 0.988); weights 1.5-6 give 0.992-0.993 at the same mean IoU (docs/boxes.md).

    The wearer's glasses (``head_weight``): the one point of a wearer known exactly in every view
    (VIO) must lie in their detection; a detection that leaves it outside loses ``head_weight x``
    the distance over the proposal's size. Two people one behind the other close to a wearer
    (nearly the same detection box, the cylinders fitting both; docs/boxes.md) differ by where
    their heads project. 0: off; people without glasses (exo-only captures) have none.

    ``depth_order``: each proposal enters the score (and the gate) by its part that nearer
    proposals leave visible (:func:`visible_parts`), since a detector boxes what it sees: a person
    half behind another gets a half-width box, which the amodal proposal matches no better than the
    nearer person's detection does. Off by default: it lowered id accuracy on every clip measured
    (tagging_s01 0.9972 -> 0.9888; docs/boxes.md, "Where identities still go wrong").
    """
    box = proposals.proposal.copy()
    grid = int(proposals.settings.get("occlusion_grid", BoxSettings.occlusion_grid))
    det_score = np.full(proposals.num_rows, np.nan)
    match_iou = np.full(proposals.num_rows, np.nan)
    det_groups: dict[tuple[str, int], np.ndarray] = {}
    for i, key in enumerate(zip(detections.view.tolist(), detections.frame.tolist())):
        det_groups.setdefault(key, []).append(i)  # type: ignore[attr-defined]
    prop_groups: dict[tuple[str, int], list[int]] = {}
    for i, key in enumerate(zip(proposals.view.tolist(), proposals.frame.tolist())):
        prop_groups.setdefault(key, []).append(i)
    # (view, person) -> (frame, matched detection box): the temporal term's memory, one frame deep
    last: dict[tuple[str, int], tuple[int, np.ndarray]] = {}
    before: dict[str, int] = {}  # view -> the frame before this one (frames need not be consecutive numbers)
    for key in sorted(prop_groups):  # per view, frames in order
        view, frame = key
        frame_before, before[view] = before.get(view), frame
        det_rows = np.asarray(det_groups.get(key, []), dtype=np.int64)
        prop_rows_arr = np.asarray(prop_groups[key])
        persons = proposals.person[prop_rows_arr].tolist()
        previous = np.full((len(prop_rows_arr), 4), np.nan)
        for j, person in enumerate(persons):
            seen = last.get((view, person))
            if seen is not None and seen[0] == frame_before:
                previous[j] = seen[1]
        compared = proposals.proposal[prop_rows_arr]
        if depth_order:
            compared = visible_parts(compared, proposals.depth[prop_rows_arr], grid)
        pi, di, iou = match_boxes(compared, detections.box[det_rows].astype(np.float64),
                                  min_iou, bottom_weight, previous, temporal_weight,
                                  proposals.head[prop_rows_arr], head_weight)
        rows = prop_rows_arr[pi]
        box[rows] = detections.box[det_rows[di]]
        det_score[rows] = detections.score[det_rows[di]]
        match_iou[rows] = iou
        for j, d in zip(pi.tolist(), di.tolist()):
            last[(view, persons[j])] = (frame, detections.box[det_rows[d]].astype(np.float64))
    matched = np.isfinite(match_iou)
    return dataclasses.replace(
        proposals, x1=box[:, 0].copy(), y1=box[:, 1].copy(), x2=box[:, 2].copy(), y2=box[:, 3].copy(),
        score=np.where(matched, det_score, 0.0), detection_score=det_score, match_iou=match_iou,
        source=np.where(matched, "refined", "proposal").astype(str), matched=matched,
        visible=matched | proposals.visible, detector=detections.source,
        settings={**proposals.settings, "min_iou": float(min_iou), "bottom_weight": float(bottom_weight),
                  "temporal_weight": float(temporal_weight), "depth_order": bool(depth_order),
                  "head_weight": float(head_weight)},
    )
