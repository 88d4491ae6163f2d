"""Import a Pose2Sim project folder (``calibration/*.qca.txt`` + ``videos/camNN.mp4``) as an
exo-only capture with known calibration (docs/capture-format.md, "Pose2Sim import").

The Qualisys ``.qca.txt`` is read as Pose2Sim's own converter reads it
(``Pose2Sim/calibration.py``, ``read_qca`` + ``calib_qca_fun``, Pose2Sim 0.10.49):

* intrinsics are in sensor sub-pixel units: ``focalLengthU/V``, ``centerPointU/V`` divided by 64
  (and the binning factor) are pixels; the principal point is shifted by ``fov_video``'s
  ``left`` / ``top``; it is used as OpenCV's (pixel (0, 0) = centre of the top-left pixel,
  the project's convention). No flip of ``v`` by the image height in 0.10.49 (checked against
  the demo's 2D keypoints: the flipped principal point triangulates worse, docs/models.md);
* the distortion ``radialDistortion1/2``, ``tangentalDistortion1/2`` divided by 64 gives
  OpenCV's ``k1 k2 p1 p2`` (``radialDistortion3`` is dropped, as Pose2Sim does);
* ``transform``: ``r11..r33`` is the world -> Qualisys-camera rotation (row-major), ``x y z``
  the camera centre in millimetres; the Qualisys camera looks along -z with y up, so OpenCV's
  camera frame is it turned by pi about x: ``R_cv_world = diag(1, -1, -1) @ R``, centre / 1000
  in metres. The Qualisys world is z up with the floor at z = 0 (its L-frame), the project's.

The capture written: ``exo/camNN/images/%05d.jpg`` (every video frame, 1-based),
``exo/camNN/intrinsics.json`` (COLMAP ``OPENCV``), ``colmap/workplace`` holding the exo poses as
a solved COLMAP text model without points (``camera_poses`` takes it as known calibration), and
``metadata.json`` (no wearers; fps from the videos). Written into a temporary sibling folder and
renamed into place, so a failed import leaves nothing.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import re
import shutil
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from eh_core.capture.colmap_text import ColmapCamera, ColmapImage, ColmapModel, write_colmap_text
from eh_core.capture.errors import CaptureFormatError

QCA_SUBPIXELS = 64.0  # Qualisys sensor units per pixel (Pose2Sim read_qca)
QCA_MM_PER_M = 1000.0
R_CV_QCA = np.diag([1.0, -1.0, -1.0])  # pi about x: Qualisys camera (y up, looks along -z) -> OpenCV
COLMAP_PIXEL_OFFSET = 0.5
_VIDEO_NAME = re.compile(r"^(cam\d{2,})\.(mp4|avi|mov|mkv)$", re.IGNORECASE)
_INTRINSIC_KEYS = ("focalLengthU", "focalLengthV", "centerPointU", "centerPointV", "radialDistortion1",
                   "radialDistortion2", "tangentalDistortion1", "tangentalDistortion2")
_TRANSFORM_KEYS = ("r11", "r12", "r13", "r21", "r22", "r23", "r31", "r32", "r33", "x", "y", "z")


@dataclasses.dataclass(frozen=True)
class QcaCamera:
    """One camera of a ``.qca.txt`` in OpenCV terms.

    name           the ``serial`` attribute (``cam01``)
    width, height  ``fov_video`` extent in pixels (binned)
    K              (3, 3) pinhole matrix, project pixel convention
    dist           (4,) OpenCV ``k1 k2 p1 p2``
    T_cam_world    (4, 4) world -> OpenCV camera, metres
    avg_residual   the calibration's ``avg-residual`` (Qualisys: millimetres)
    """

    name: str
    width: int
    height: int
    K: np.ndarray
    dist: np.ndarray
    T_cam_world: np.ndarray
    avg_residual: float

    @property
    def centre(self) -> np.ndarray:
        """(3,) camera centre in the world, metres."""
        R, t = self.T_cam_world[:3, :3], self.T_cam_world[:3, 3]
        return -R.T @ t

    def colmap_params(self) -> list[float]:
        """COLMAP ``OPENCV`` ``fx fy cx cy k1 k2 p1 p2`` (COLMAP pixel convention: +0.5)."""
        K = self.K
        return [float(K[0, 0]), float(K[1, 1]), float(K[0, 2]) + COLMAP_PIXEL_OFFSET,
                float(K[1, 2]) + COLMAP_PIXEL_OFFSET, *map(float, self.dist)]


def _number(path: Path, element: ET.Element, key: str, camera: str) -> float:
    raw = element.get(key)
    if raw is None:
        raise CaptureFormatError(path, f"camera {camera!r}: <{element.tag}> has no attribute {key!r}")
    try:
        value = float(raw)
    except ValueError:
        raise CaptureFormatError(path, f"camera {camera!r}: <{element.tag}> {key}={raw!r} is not a number") from None
    if not math.isfinite(value):
        raise CaptureFormatError(path, f"camera {camera!r}: <{element.tag}> {key}={raw!r} is not finite")
    return value


def _child(path: Path, camera_el: ET.Element, tag: str, camera: str) -> ET.Element:
    el = camera_el.find(tag)
    if el is None:
        raise CaptureFormatError(path, f"camera {camera!r} has no <{tag}> element")
    return el


def read_qca(path: str | os.PathLike[str], binning_factor: int = 1) -> list[QcaCamera]:
    """The video cameras of a Qualisys ``.qca.txt`` (model containing ``video`` or ``none``, as
    Pose2Sim selects them), sorted by name. Raises CaptureFormatError naming the file (and line
    for invalid XML) for a missing file, bad XML, a missing / non-numeric attribute or a
    transform that is not a rotation."""
    path = Path(path)
    if not path.is_file():
        raise CaptureFormatError(path, "calibration file not found")
    if binning_factor < 1:
        raise ValueError(f"binning_factor must be >= 1, got {binning_factor}")
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise CaptureFormatError(path, f"invalid XML: {exc}", exc.position[0]) from None
    cameras = []
    for camera_el in root.findall("cameras/camera"):
        name = camera_el.get("serial") or ""
        if not any(m in (camera_el.get("model") or "").lower() for m in ("video", "none")):
            continue  # marker-only cameras have no video
        if not re.fullmatch(r"cam\d{2,}", name):
            raise CaptureFormatError(path, f"camera serial {name!r} is not a camNN name (the videos are camNN.mp4)")
        fov = _child(path, camera_el, "fov_video", name)
        left, right, top, bottom = (_number(path, fov, k, name) for k in ("left", "right", "top", "bottom"))
        width = (right - left + 1) / binning_factor
        height = (bottom - top + 1) / binning_factor
        if width <= 0 or height <= 0:
            raise CaptureFormatError(path, f"camera {name!r}: empty fov_video {left, right, top, bottom}")
        intr = _child(path, camera_el, "intrinsic", name)
        v = {k: _number(path, intr, k, name) / QCA_SUBPIXELS / binning_factor for k in _INTRINSIC_KEYS}
        K = np.array([[v["focalLengthU"], 0.0, v["centerPointU"] - left],
                      [0.0, v["focalLengthV"], v["centerPointV"] - top],
                      [0.0, 0.0, 1.0]])
        dist = np.array([v["radialDistortion1"], v["radialDistortion2"],
                         v["tangentalDistortion1"], v["tangentalDistortion2"]])
        tr = _child(path, camera_el, "transform", name)
        t = {k: _number(path, tr, k, name) for k in _TRANSFORM_KEYS}
        R_qca_world = np.array([[t["r11"], t["r12"], t["r13"]], [t["r21"], t["r22"], t["r23"]],
                                [t["r31"], t["r32"], t["r33"]]])
        if np.abs(R_qca_world @ R_qca_world.T - np.eye(3)).max() > 1e-6 or np.linalg.det(R_qca_world) <= 0:
            raise CaptureFormatError(path, f"camera {name!r}: <transform> r11..r33 is not a rotation")
        centre = np.array([t["x"], t["y"], t["z"]]) / QCA_MM_PER_M
        R = R_CV_QCA @ R_qca_world
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = -R @ centre
        residual = camera_el.get("avg-residual")
        cameras.append(QcaCamera(name, int(round(width)), int(round(height)), K, dist, T,
                                 float(residual) if residual is not None else float("nan")))
    if not cameras:
        raise CaptureFormatError(path, "no video camera in <cameras> (model 'video' or 'none')")
    names = [c.name for c in cameras]
    if len(set(names)) != len(names):
        raise CaptureFormatError(path, f"duplicate camera serials: {sorted(names)}")
    return sorted(cameras, key=lambda c: c.name)


def find_qca(demo_dir: Path) -> Path:
    """The one ``calibration/*.qca.txt`` of a Pose2Sim project folder."""
    calib = demo_dir / "calibration"
    found = sorted(calib.glob("*.qca.txt")) if calib.is_dir() else []
    if len(found) != 1:
        raise CaptureFormatError(calib, f"expected one *.qca.txt calibration file, found {len(found)}")
    return found[0]


def find_videos(demo_dir: Path) -> dict[str, Path]:
    """camera name -> video file (``videos/camNN.mp4``)."""
    folder = demo_dir / "videos"
    if not folder.is_dir():
        raise CaptureFormatError(folder, "videos folder not found")
    out = {}
    for p in sorted(folder.iterdir()):
        m = _VIDEO_NAME.match(p.name)
        if m:
            out[m.group(1).lower()] = p
    if not out:
        raise CaptureFormatError(folder, "no camNN video (camNN.mp4)")
    return out


@dataclasses.dataclass(frozen=True)
class ImportReport:
    """What :func:`import_pose2sim` wrote: the capture folder, cameras, frames, fps and notes
    (e.g. a video narrower than its calibrated field of view)."""

    capture_dir: Path
    cameras: list
    frames: int
    fps: float
    notes: list


def _extract_frames(video: Path, out_dir: Path, max_frames: int | None, jpeg_quality: int) -> tuple[int, int, int, float]:
    """Every frame (up to ``max_frames``) as ``%05d.jpg`` from 1; returns (frames, width, height, fps)."""
    import cv2

    cap = cv2.VideoCapture(str(video))
    if not cap.isOpened():
        raise CaptureFormatError(video, "cannot open the video (OpenCV)")
    fps = float(cap.get(cv2.CAP_PROP_FPS))
    out_dir.mkdir(parents=True)
    count, size = 0, None
    try:
        while max_frames is None or count < max_frames:
            ok, image = cap.read()
            if not ok:
                break
            if size is None:
                size = image.shape[1], image.shape[0]
            elif (image.shape[1], image.shape[0]) != size:
                raise CaptureFormatError(video, f"frame {count + 1} is {image.shape[1]}x{image.shape[0]}, "
                                         f"the first was {size[0]}x{size[1]}")
            count += 1
            if not cv2.imwrite(str(out_dir / f"{count:05d}.jpg"), image, [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality]):
                raise OSError(f"{out_dir / f'{count:05d}.jpg'}: could not write")
    finally:
        cap.release()
    if count == 0:
        raise CaptureFormatError(video, "no decodable frame")
    if not (fps > 0 and math.isfinite(fps)):
        raise CaptureFormatError(video, f"no frame rate in the video (got {fps})")
    return count, size[0], size[1], fps


def import_pose2sim(demo_dir: str | os.PathLike[str], out_clip: str | os.PathLike[str], *,
                    max_frames: int | None = None, binning_factor: int = 1, jpeg_quality: int = 95,
                    clip: str | None = None) -> ImportReport:
    """Write the Pose2Sim project ``demo_dir`` as the exo-only capture ``out_clip`` (which must
    not exist). ``max_frames``: only the first frames of each video (tests). Raises
    CaptureFormatError naming the file for a bad calibration or video, or a camera without its
    video; ``FileExistsError`` when ``out_clip`` exists."""
    demo_dir, out_clip = Path(demo_dir), Path(out_clip)
    if not demo_dir.is_dir():
        raise CaptureFormatError(demo_dir, "Pose2Sim project folder not found")
    if out_clip.exists():
        raise FileExistsError(f"{out_clip}: already exists (the import writes a new capture folder)")
    qca = find_qca(demo_dir)
    cameras = read_qca(qca, binning_factor)
    videos = find_videos(demo_dir)
    missing = [c.name for c in cameras if c.name not in videos]
    if missing:
        raise CaptureFormatError(demo_dir / "videos", f"no video for calibrated camera(s) {', '.join(missing)}")
    out_clip.parent.mkdir(parents=True, exist_ok=True)
    tmp = out_clip.parent / f".{out_clip.name}.importing-{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    try:
        notes, counts, fps_seen, colmap_cams, colmap_images = [], {}, {}, {}, {}
        for i, cam in enumerate(cameras, start=1):
            n, w, h, fps = _extract_frames(videos[cam.name], tmp / "exo" / cam.name / "images", max_frames,
                                           jpeg_quality)
            counts[cam.name], fps_seen[cam.name] = n, fps
            if (w, h) != (cam.width, cam.height):
                # Pose2Sim uses the calibrated size; the pixels keep their coordinates (same origin).
                notes.append(f"{cam.name}: video is {w}x{h}, calibrated field of view {cam.width}x{cam.height}")
            params = cam.colmap_params()
            (tmp / "exo" / cam.name / "intrinsics.json").write_text(
                json.dumps({"model": "OPENCV", "width": w, "height": h, "params": params}) + "\n")
            colmap_cams[i] = ColmapCamera(i, "OPENCV", w, h, np.asarray(params))
            R, t = cam.T_cam_world[:3, :3], cam.T_cam_world[:3, 3]
            colmap_images[i] = ColmapImage(i, _qvec(R), t.copy(), i, f"{cam.name}/00001.jpg",
                                           np.zeros((0, 2)), np.zeros(0, dtype=np.int64))
        frames = min(counts.values())
        if len(set(counts.values())) > 1:  # every view holds the same frames: cut to the shortest
            notes.append(f"videos differ in length {counts}: kept the first {frames} frames of each")
            for name, n in counts.items():
                for f in range(frames + 1, n + 1):
                    (tmp / "exo" / name / "images" / f"{f:05d}.jpg").unlink()
        fps_values = sorted(set(round(v, 3) for v in fps_seen.values()))
        if len(fps_values) > 1:
            raise CaptureFormatError(demo_dir / "videos", f"videos have different frame rates {fps_seen}")
        write_colmap_text(ColmapModel(colmap_cams, colmap_images, {}), tmp / "colmap" / "workplace")
        meta = {"format": "egohumans-capture", "version": 1, "scene": "pose2sim", "split": "test",
                "fps": fps_values[0], "wearers": {}, "simulated": [],
                "generator": {"importer": "eh import pose2sim", "source": str(demo_dir.resolve()),
                              "calibration": qca.name, "binning_factor": binning_factor,
                              "avg_residual_mm": {c.name: c.avg_residual for c in cameras}, "notes": notes}}
        if clip is not None:
            meta["clip"] = clip
        (tmp / "metadata.json").write_text(json.dumps(meta, indent=1) + "\n")
        os.rename(tmp, out_clip)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return ImportReport(out_clip, [c.name for c in cameras], frames, fps_values[0], notes)


def _qvec(R: np.ndarray) -> np.ndarray:
    """(4,) COLMAP scalar-first unit quaternion of a rotation."""
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(R).as_quat()
    q = np.array([w, x, y, z])
    return q / np.linalg.norm(q)
