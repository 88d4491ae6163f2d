"""Cylinder projection into pinhole and Aria views, filters, occlusion, Hungarian refinement."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from eh_core.boxes import BoxSettings, Boxes2D, match_boxes, occlusion_ratios, propose_boxes, refine_boxes
from eh_core.camera_poses import CameraPoses, pad_params
from eh_core.capture.estimates import Detections
from eh_core.capture.manifest import ClipManifest
from eh_core.cylinders import compute_cylinders

# OpenCV camera looking along world +y (x right = +x, y down = -z) or along -y (x right = -x).
LOOK_PLUS_Y = np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]])
LOOK_MINUS_Y = np.array([[-1.0, 0, 0], [0, 0, -1], [0, -1, 0]])
EXO_W, EXO_H, ARIA = 160, 120, 96


def _pose(R_world_cam, centre):
    T = np.eye(4)
    T[:3, :3] = R_world_cam
    T[:3, 3] = centre
    return T


def _rig(person0_x: float = 0.0):
    """One pinhole exo camera 6 m south of the scene, two Aria wearers facing each other:
    aria01 (person 0) at y = 0 looking -y, aria02 (person 1) at y = -3 looking +y. One frame."""
    heads = {"aria01": np.array([person0_x, 0.0, 1.6]), "aria02": np.array([0.0, -3.0, 1.5])}
    looks = {"aria01": LOOK_MINUS_Y, "aria02": LOOK_PLUS_Y}
    rows = [("cam01", -1, "PINHOLE", EXO_W, EXO_H, [100, 100, 80.5, 60.5], _pose(LOOK_PLUS_Y, [0, -6, 1.0]))]
    aria_params = [40, 40, 48.5, 48.5] + [0.0] * 12  # RAD_TAN_THIN_PRISM_FISHEYE, no distortion
    for device, head in heads.items():
        for stream, dx in (("rgb", 0.0), ("left", -0.05), ("right", 0.05)):
            rows.append((f"{device}/{stream}", 1, "RAD_TAN_THIN_PRISM_FISHEYE", ARIA, ARIA, aria_params,
                         _pose(looks[device], head + [dx, 0, 0])))
    poses = CameraPoses(
        view=np.array([r[0] for r in rows]), frame=np.array([r[1] for r in rows]),
        model=np.array([r[2] for r in rows]), width=np.array([r[3] for r in rows]),
        height=np.array([r[4] for r in rows]), params=np.array([pad_params(r[5]) for r in rows]),
        T_world_cam=np.array([r[6] for r in rows]), ground_normal=[0.0, 0.0, 1.0], ground_offset=0.0,
        source="test", devices={}, exo_reprojection_error_px=0.0,
    )
    views = [r[0] for r in rows]
    manifest = ClipManifest(
        view=np.array(views), device=np.array([v.split("/")[0] for v in views]),
        kind=np.array(["exo" if v.startswith("cam") else "ego" for v in views]),
        stream=np.array([v.split("/")[1] if "/" in v else "" for v in views]),
        width=np.array([r[3] for r in rows]), height=np.array([r[4] for r in rows]),
        num_images=np.ones(len(rows), int), image_dir=np.array(views), clip="rig", root="/nonexistent",
        scene="", split="train", fps=20.0, frames=[1], timestamps_s=[0.0], wearers={"aria01": 0, "aria02": 1},
        has_colmap=False, has_mps=[], has_gt=False, simulated=[],
    )
    return poses, manifest, compute_cylinders(poses, manifest.wearers)


def _row(boxes: Boxes2D, view: str, person: int) -> int:
    (i,) = np.flatnonzero((boxes.view == view) & (boxes.person == person))
    return int(i)


def test_pinhole_box_contains_the_projected_cylinder_and_is_tight():
    poses, manifest, cyl = _rig()
    boxes = propose_boxes(cyl, poses, manifest)
    camera = poses.posed_camera("cam01", 1)
    for person in (0, 1):
        box = boxes.boxes[_row(boxes, "cam01", person)]
        k = int(np.flatnonzero(cyl.person == person)[0])
        axis = cyl.center_bottom[k] + np.linspace(0, 1, 11)[:, None] * cyl.height[k] * cyl.axis[k]
        px = camera.world_to_pixel(axis)
        assert np.all((px >= box[:2] - 1e-9) & (px <= box[2:] + 1e-9))
        # silhouette width of a vertical cylinder at distance d seen level: 2 r f / sqrt(d^2 - r^2);
        # 2 % tolerance: 24 samples round the rim miss the tangent points by < 0.2 %, plus the
        # camera is 0.6 m lower than the cylinder's middle
        d = cyl.center_bottom[k, 1] + 6.0
        assert box[2] - box[0] == pytest.approx(2 * 0.3 * 100 / np.sqrt(d**2 - 0.3**2), rel=0.02)
    # person 1 (3 m from the camera) is nearer than person 0 (6 m) and hides part of them
    assert boxes.depth[_row(boxes, "cam01", 1)] < boxes.depth[_row(boxes, "cam01", 0)]
    assert boxes.occlusion[_row(boxes, "cam01", 1)] == 0.0 and boxes.occlusion[_row(boxes, "cam01", 0)] > 0.5


def test_aria_views_never_box_their_own_wearer():
    poses, manifest, cyl = _rig()
    boxes = propose_boxes(cyl, poses, manifest)
    for stream in ("rgb", "left", "right"):
        assert set(boxes.person[boxes.view == f"aria01/{stream}"].tolist()) == {1}
        assert set(boxes.person[boxes.view == f"aria02/{stream}"].tolist()) == {0}
    # aria02/rgb looks at person 0 through the fisheye: the box holds the projected axis
    camera = poses.posed_camera("aria02/rgb", 1)
    box = boxes.boxes[_row(boxes, "aria02/rgb", 0)]
    k = int(np.flatnonzero(cyl.person == 0)[0])
    px = camera.world_to_pixel(cyl.center_bottom[k] + np.linspace(0, 1, 11)[:, None] * cyl.height[k] * cyl.axis[k])
    assert np.all(np.isfinite(px)) and np.all((px >= box[:2] - 1e-9) & (px <= box[2:] + 1e-9))


def test_truncated_boxes_are_clipped_and_tiny_ones_dropped():
    poses, manifest, cyl = _rig(person0_x=4.6)  # person 0 across the right edge of cam01
    boxes = propose_boxes(cyl, poses, manifest)
    box = boxes.boxes[_row(boxes, "cam01", 0)]
    assert box[2] == EXO_W - 0.5 and box[0] < EXO_W - 0.5  # clipped exactly at the image edge
    assert 0 < boxes.in_image[_row(boxes, "cam01", 0)] < 1
    strict = propose_boxes(cyl, poses, manifest, BoxSettings(min_area_ratio_exo=0.2))  # boxes are < 20 % of cam01
    assert "cam01" not in strict.view.tolist() and "aria01/rgb" in strict.view.tolist()


def _proposals(boxes: np.ndarray, view="cam01", frame=1) -> Boxes2D:
    n = len(boxes)
    return Boxes2D(
        view=np.full(n, view), frame=np.full(n, frame), person=np.arange(n), x1=boxes[:, 0], y1=boxes[:, 1],
        x2=boxes[:, 2], y2=boxes[:, 3], proposal=boxes, score=np.zeros(n), detection_score=np.full(n, np.nan),
        match_iou=np.full(n, np.nan), source=np.full(n, "proposal"), matched=np.zeros(n, bool),
        depth=np.arange(n, dtype=float), occlusion=np.zeros(n), in_image=np.ones(n), visible=np.ones(n, bool),
        head=np.full((n, 2), np.nan), detector="", settings={},
    )


def test_refinement_is_a_global_assignment_with_min_iou():
    # IoUs: proposal 0 - A 2/3, 0 - B 1/3; proposal 1 - A 2/3, 1 - B 1/19. Greedy (first best pair)
    # gives A to 0 and leaves 1 with B (below 0.1: unmatched); the Hungarian optimum gives B to 0
    # and A to 1 (total 1/3 + 2/3 > 2/3 + 1/19).
    props = np.array([[0, 0, 10, 10], [4, 0, 14, 10], [100, 100, 110, 110]], float)
    dets = np.array([[2, 0, 12, 10], [-5, 0, 5, 10], [30, 30, 40, 40]], float)
    det = Detections(view=np.full(3, "cam01"), frame=np.full(3, 1), box=dets.astype(np.float32),
                     score=np.array([0.9, 0.8, 0.7], np.float32), source="unit", simulated=False, parameters={})
    refined = refine_boxes(_proposals(props), det, min_iou=0.1)
    assert refined.matched.tolist() == [True, True, False] and refined.source.tolist() == ["refined", "refined", "proposal"]
    np.testing.assert_array_equal(refined.boxes[0], dets[1])  # proposal 0 <- B
    np.testing.assert_array_equal(refined.boxes[1], dets[0])  # proposal 1 <- A
    np.testing.assert_array_equal(refined.boxes[2], props[2])  # unmatched: the proposal is kept
    np.testing.assert_allclose(refined.detection_score[:2], [0.8, 0.9], rtol=1e-6)  # float32 scores
    assert np.isnan(refined.detection_score[2]) and refined.score[2] == 0.0
    np.testing.assert_allclose(refined.match_iou[:2], [1 / 3, 2 / 3], rtol=1e-12)  # 50/150, 80/120; fp only
    # min IoU 0.4 rejects the 1/3 pair: proposal 0 stays a proposal
    strict = refine_boxes(_proposals(props), det, min_iou=0.4)
    assert strict.matched.tolist() == [False, True, False]
    # detections of another frame are never used
    other = refine_boxes(_proposals(props, frame=2), det)
    assert not other.matched.any()


def test_match_boxes_and_occlusion_helpers():
    a, b, iou = match_boxes(np.zeros((0, 4)), np.ones((2, 4)), 0.1)
    assert len(a) == len(b) == len(iou) == 0
    boxes = np.array([[0, 0, 10, 10], [5, 0, 15, 10], [20, 20, 30, 30]], float)
    occ = occlusion_ratios(boxes, np.array([1.0, 2.0, 0.5]), grid=10)
    np.testing.assert_allclose(occ, [0.0, 0.5, 0.0])  # left half of box 1 behind box 0: 50 of 100 samples


def test_refinement_bottom_edges_separate_people_one_behind_another():
    # A far person (proposal 0, feet at y = 160) and a near one (proposal 1, feet at y = 170)
    # overlapping in one view; each detection is 3-4 px off sideways towards the other person
    # (lean: the cylinder's axis runs through the head). Plain IoU pairs them crosswise
    # (0.747 + 0.667 > 0.718 + 0.677); the bottom-edge term (1 px vs 9-10 px) pairs them right.
    props = np.array([[100, 100, 120, 160], [104, 95, 126, 170]], float)
    dets = np.array([[103, 101, 123, 161], [100, 96, 122, 169]], float)
    det = Detections(view=np.full(2, "cam01"), frame=np.full(2, 1), box=dets.astype(np.float32),
                     score=np.array([0.9, 0.8], np.float32), source="unit", simulated=False, parameters={})
    plain = refine_boxes(_proposals(props), det, bottom_weight=0.0)
    np.testing.assert_array_equal(plain.boxes, dets[::-1])  # swapped: what the term is for
    refined = refine_boxes(_proposals(props), det)
    np.testing.assert_array_equal(refined.boxes, dets)
    assert refined.settings["bottom_weight"] == BoxSettings().bottom_weight
    # the gate stays on IoU: with min IoU above both right pairs, nothing is matched
    assert not refine_boxes(_proposals(props), det, min_iou=0.75).matched.any()


def test_refinement_keeps_a_persons_detection_from_one_frame_to_the_next():
    # Frame 1: two people side by side, each proposal on its detection. Frame 2: they have moved a
    # few pixels (the detections), but their proposals are off by 15-20 px towards each other, so
    # per frame each proposal overlaps the other person's detection more (IoU 0.33 + 0.38 against
    # 0.14 + 0.11): per-frame matching swaps them. The detections overlap their frame-1
    # predecessors by 0.82 / 0.74 and the other person's by 0: the temporal term keeps the ids.
    frame1_props = np.array([[100, 100, 120, 160], [130, 100, 150, 160]], float)
    frame1_dets = np.array([[101, 100, 121, 160], [131, 100, 151, 160]], float)
    frame2_props = np.array([[118, 100, 138, 160], [112, 100, 132, 160]], float)
    frame2_dets = np.array([[103, 100, 123, 160], [128, 100, 148, 160]], float)
    p1, p2 = _proposals(frame1_props, frame=1), _proposals(frame2_props, frame=2)
    props = Boxes2D(**{f.name: (np.concatenate([getattr(p1, f.name), getattr(p2, f.name)])
                                if isinstance(getattr(p1, f.name), np.ndarray) else getattr(p1, f.name))
                       for f in dataclasses.fields(Boxes2D)})
    det = Detections(view=np.full(4, "cam01"), frame=np.array([1, 1, 2, 2]),
                     box=np.concatenate([frame1_dets, frame2_dets]).astype(np.float32),
                     score=np.full(4, 0.9, np.float32), source="unit", simulated=False, parameters={})
    per_frame = refine_boxes(props, det, temporal_weight=0.0)
    np.testing.assert_array_equal(per_frame.boxes[2:], frame2_dets[::-1])  # swapped
    tracked = refine_boxes(props, det)
    np.testing.assert_array_equal(tracked.boxes[:2], frame1_dets)
    np.testing.assert_array_equal(tracked.boxes[2:], frame2_dets)  # each person keeps their own
    assert tracked.settings["temporal_weight"] == BoxSettings().temporal_weight > 0
    # without a frame before (the detections alone in frame 2) the proposals decide: swapped again
    alone = refine_boxes(p2, Detections(view=np.full(2, "cam01"), frame=np.full(2, 2), box=frame2_dets.astype(np.float32),
                                        score=np.full(2, 0.9, np.float32), source="unit", simulated=False,
                                        parameters={}))
    np.testing.assert_array_equal(alone.boxes, frame2_dets[::-1])


def test_visible_parts_crop_a_box_to_what_nearer_boxes_leave_uncovered():
    """The far box's left half is behind the near one: its visible part is the right half (to a
    lattice cell); a box covered whole, and the nearest box, come back unchanged."""
    from eh_core.boxes import visible_parts

    boxes = np.array([[0.0, 0.0, 60.0, 120.0],  # near, covers x < 60
                      [0.0, 0.0, 120.0, 120.0],  # far: x 60..120 visible
                      [10.0, 10.0, 50.0, 110.0]])  # farthest, inside the near box: covered whole
    out = visible_parts(boxes, np.array([2.0, 5.0, 8.0]), grid=12)
    np.testing.assert_array_equal(out[0], boxes[0])
    np.testing.assert_allclose(out[1], [60.0, 0.0, 120.0, 120.0], atol=120 / 12)
    np.testing.assert_array_equal(out[2], boxes[2])


def test_the_glasses_decide_between_two_people_behind_one_another():
    """Two wearers one behind the other: their proposals are the same box and fit both detections
    alike (A, and B 1 px to the right). Proposal 0's glasses project just right of A, inside B only,
    proposal 1's inside both: the head term gives B to 0 and A to 1; at weight 0 (or without
    glasses, NaN) the tie goes the other way."""
    props = np.array([[0, 0, 20, 40], [0, 0, 20, 40]], float)
    dets = np.array([[0, 0, 20, 40], [1, 0, 21, 40]], float)
    det = Detections(view=np.full(2, "cam01"), frame=np.full(2, 1), box=dets.astype(np.float32),
                     score=np.full(2, 0.9, np.float32), source="unit", simulated=False, parameters={})
    heads = dataclasses.replace(_proposals(props), head=np.array([[20.5, 5.0], [10.0, 5.0]]))
    np.testing.assert_array_equal(refine_boxes(heads, det, head_weight=1.0).boxes, dets[::-1])
    np.testing.assert_array_equal(refine_boxes(heads, det, head_weight=0.0).boxes, dets)
    np.testing.assert_array_equal(refine_boxes(_proposals(props), det, head_weight=1.0).boxes, dets)
