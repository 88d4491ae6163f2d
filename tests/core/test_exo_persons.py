"""``eh_core.exo_persons``: cylinders of an exo-only capture from detection boxes alone. Boxes are
the projections of known standing people (a box from head top to feet, like a detector's) into
four cameras around a play area; the cylinders must stand where the people stand, as tall as
their box tops, with one identity each over the frames."""

from __future__ import annotations

import numpy as np

from eh_core.camera_poses import STATIC_FRAME, CameraPoses
from eh_core.cameras import PinholeCamera, PosedCamera
from eh_core.cameras.colmap_lens import pad_params
from eh_core.capture.estimates import Detections
from eh_core.exo_persons import ExoPersonSettings, exo_person_cylinders

W, H, F = 1088, 1920, 1680.0


def _rig() -> tuple[CameraPoses, dict]:
    cams, rows = {}, {k: [] for k in ("view", "T", "params")}
    for i, (x, y) in enumerate([(3.5, 0.0), (0.0, 3.5), (-3.5, 0.0), (0.0, -3.5)], start=1):
        cam = PosedCamera.look_at(PinholeCamera(np.array([[F, 0, W / 2], [0, F, H / 2], [0, 0, 1]]), W, H),
                                  centre=(x, y, 1.9), target=(0.0, 0.0, 0.9))
        view = f"cam{i:02d}"
        cams[view] = cam
        rows["view"].append(view), rows["T"].append(cam.T_world_cam)
        rows["params"].append(pad_params(np.array([F, F, W / 2 + 0.5, H / 2 + 0.5])))
    n = len(cams)
    poses = CameraPoses(view=np.array(rows["view"]), frame=np.full(n, STATIC_FRAME), model=np.full(n, "PINHOLE"),
                        width=np.full(n, W), height=np.full(n, H), params=np.array(rows["params"]),
                        T_world_cam=np.array(rows["T"]), ground_normal=[0.0, 0.0, 1.0], ground_offset=0.0,
                        source="known_calibration", devices={}, exo_reprojection_error_px=float("nan"))
    return poses, cams


def _box(cam: PosedCamera, feet: np.ndarray, top: float) -> np.ndarray:
    """The image box of an upright 0.5 m wide person from the floor to ``top``."""
    ring = np.array([[np.cos(a) * 0.25, np.sin(a) * 0.25] for a in np.linspace(0, 2 * np.pi, 16, endpoint=False)])
    pts = np.array([[feet[0] + dx, feet[1] + dy, z] for dx, dy in ring for z in (0.0, top)])
    uv = cam.world_to_pixel(pts)
    return np.r_[uv.min(axis=0), uv.max(axis=0)]


def _detections(cams: dict, people: dict, frames: range, drop: set = frozenset()) -> Detections:
    rows = {k: [] for k in ("view", "frame", "box", "score")}
    for f in frames:
        for pid, (start, velocity, top) in people.items():
            feet = np.asarray(start) + (f - frames[0]) * np.asarray(velocity)
            for view, cam in cams.items():
                if (pid, view) in drop:
                    continue
                rows["view"].append(view), rows["frame"].append(f)
                rows["box"].append(_box(cam, feet, top)), rows["score"].append(0.9 - 0.1 * pid)
    return Detections(view=np.array(rows["view"]), frame=np.array(rows["frame"]),
                      box=np.array(rows["box"], dtype=np.float32), score=np.array(rows["score"], dtype=np.float32),
                      source="test", simulated=True, parameters={})


def test_one_person_stands_where_the_boxes_put_them():
    poses, cams = _rig()
    people = {0: ((0.4, -0.3), (0.01, 0.0), 1.8)}
    cyl = exo_person_cylinders(_detections(cams, people, range(1, 6)), poses)
    assert cyl.person.tolist() == [0] * 5 and cyl.frame.tolist() == [1, 2, 3, 4, 5]
    expected = np.array([[0.4 + 0.01 * k, -0.3, 0.0] for k in range(5)])
    # the box centre ray passes through the body's centre only approximately (perspective): 5 cm
    assert np.abs(cyl.center_bottom - expected).max() < 0.05
    assert np.abs(cyl.height - 1.8).max() < 0.05
    np.testing.assert_allclose(cyl.axis, np.tile([0.0, 0.0, 1.0], (5, 1)))
    assert set(cyl.device.tolist()) == {""} and cyl.source == "known_calibration"


def test_two_people_apart_keep_their_identities_and_a_single_view_is_not_a_person():
    poses, cams = _rig()
    people = {0: ((-1.0, 0.5), (0.02, 0.0), 1.7), 1: ((1.2, -0.5), (-0.02, 0.01), 1.6),
              2: ((0.0, 2.0), (0.0, 0.0), 1.75)}
    drop = {(2, v) for v in ("cam02", "cam03", "cam04")}  # person 2 seen by cam01 only
    cyl = exo_person_cylinders(_detections(cams, people, range(10, 20), drop), poses)
    assert sorted(set(cyl.person.tolist())) == [0, 1]
    for pid, (start, velocity, top) in list(people.items())[:2]:
        rows = np.flatnonzero(cyl.person == pid)
        assert cyl.frame[rows].tolist() == list(range(10, 20))
        expected = np.asarray(start) + (cyl.frame[rows, None] - 10) * np.asarray(velocity)
        assert np.abs(cyl.center_bottom[rows, :2] - expected).max() < 0.05
        assert np.abs(cyl.height[rows] - top).max() < 0.05


def test_detections_below_the_score_gate_are_ignored():
    poses, cams = _rig()
    det = _detections(cams, {0: ((0.0, 0.0), (0.0, 0.0), 1.7)}, range(1, 3))
    low = Detections(view=det.view, frame=det.frame, box=det.box, score=np.full(det.num_rows, 0.2, np.float32),
                     source="test", simulated=True, parameters={})
    assert exo_person_cylinders(low, poses, ExoPersonSettings(min_score=0.5)).num_rows == 0


def test_two_people_side_by_side_make_no_ghosts():
    """Two people 0.9 m apart, seen by all four views: exactly two persons, each where it stands
    (no third made of two people's boxes). The real two-person case is measured in docs/boxes.md."""
    poses, cams = _rig()
    people = {0: ((-0.45, 0.2), (0.0, 0.0), 1.75), 1: ((0.45, -0.2), (0.0, 0.0), 1.35)}
    cyl = exo_person_cylinders(_detections(cams, people, range(1, 4)), poses)
    assert sorted(set(cyl.person.tolist())) == [0, 1] and cyl.num_rows == 6
    for start, _, top in people.values():  # ids are in order of discovery: match by position
        pid = cyl.person[np.argmin(np.linalg.norm(cyl.center_bottom[:, :2] - start, axis=1))]
        rows = np.flatnonzero(cyl.person == pid)
        assert rows.size == 3 and np.abs(cyl.center_bottom[rows, :2] - start).max() < 0.05
        assert np.abs(cyl.height[rows] - top).max() < 0.05
