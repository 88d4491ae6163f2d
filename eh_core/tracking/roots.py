"""3D person roots for the 3D-aided trackers: what an ego frame offers (:class:`EgoFrame`), the
:class:`RootEstimator` protocol, SimpleBaseline's estimator and our weight-free one (paper sec. 5, Table 1).

* :class:`MonocularDepthRootEstimator` (``"simple_baseline"``, the paper's SimpleBaseline): a
  pluggable monocular depth model (:class:`DepthModel`; :class:`OnnxDepthModel` runs an ONNX file
  the user supplies: the paper uses MiDaS, and no depth weights ship with the project) gives a
  depth map; the root lies on the ray through the box centre at the mean depth inside the box.
* :class:`GroundContactRootEstimator` (``"ground_contact"``, the "ground-contact baseline", weight-free): the
  person stands on the ground plane. The box's ground-contact pixel (the middle of the box side
  that points "down" in the image, see :func:`image_down_directions`) is unprojected through the
  RGB lens (fisheye aware), the ray is intersected with the ground plane, and the root (pelvis)
  is that contact point moved ``contact_offset_m`` away from the camera along the ground and
  raised along the plane normal by ``root_height_m``. Not in the paper; a separate Table-1 row.

Both return roots in the RGB camera frame (OpenCV axes, metres); the tracker maps them to the
world through the frame's camera pose for its KF-3D.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path
from typing import Protocol, runtime_checkable

import cv2
import numpy as np

from eh_core.camera_poses import CameraPoses
from eh_core.cameras import PosedCamera
from eh_core.capture import CaptureFormatError, ClipManifest


@dataclasses.dataclass(frozen=True)
class EgoFrame:
    """One ego RGB frame of one Aria device and what a root estimator may use."""

    device: str  # "aria01"
    frame: int
    rgb_path: Path  # the RGB image of this frame (view f"{device}/rgb")
    left_path: Path | None  # the SLAM left / right images of the same frame (None if absent)
    right_path: Path | None
    camera: PosedCamera  # the RGB camera at this frame: camera_poses.posed_camera(f"{device}/rgb", frame)
    ground_normal: np.ndarray  # (3,) camera_poses.ground_plane(): n . x + d = 0 in world, n up
    ground_offset: float


@runtime_checkable
class RootEstimator(Protocol):
    name: str  # "simple_baseline", "egoformer", ...

    def estimate(self, frame: EgoFrame, boxes_xyxy: np.ndarray) -> np.ndarray:
        """boxes (N, 4) [x0, y0, x1, y1] RGB pixels -> (N, 3) person roots (pelvis) in the RGB camera
        frame (OpenCV axes, metres); NaN rows where no estimate."""
        ...


def ego_frames(capture_dir: Path, manifest: ClipManifest, camera_poses: CameraPoses, device: str) -> list[EgoFrame]:
    """Every RGB frame of ``device`` (manifest order) that ``camera_poses`` has a pose for.

    Raises ValueError when the manifest has no RGB stream for ``device``."""
    capture_dir = Path(capture_dir)
    dirs = {str(v): str(d) for v, d in zip(manifest.view, manifest.image_dir)}
    rgb_view = f"{device}/rgb"
    if rgb_view not in dirs:
        raise ValueError(f"{capture_dir}: no RGB stream {rgb_view!r} in the clip (ego devices: {manifest.ego_devices})")
    posed = set(camera_poses.frames_of(rgb_view).tolist())
    normal, offset = camera_poses.ground_plane
    out = []
    for frame in manifest.frames:
        if int(frame) not in posed:
            continue
        name = f"{int(frame):05d}.jpg"
        slam = {s: (capture_dir / dirs[f"{device}/{s}"] / name) if f"{device}/{s}" in dirs else None
                for s in ("left", "right")}
        out.append(EgoFrame(
            device=device, frame=int(frame), rgb_path=capture_dir / dirs[rgb_view] / name,
            left_path=slam["left"], right_path=slam["right"],
            camera=camera_poses.posed_camera(rgb_view, int(frame)),
            ground_normal=normal.copy(), ground_offset=offset,
        ))
    return out


def check_boxes(boxes_xyxy: np.ndarray) -> np.ndarray:
    """(N, 4) float64 ``[x0, y0, x1, y1]``; ValueError for another shape."""
    boxes = np.asarray(boxes_xyxy, dtype=np.float64)
    if boxes.size == 0:
        return boxes.reshape(0, 4)
    if boxes.ndim != 2 or boxes.shape[1] != 4:
        raise ValueError(f"boxes must be (N, 4) [x0, y0, x1, y1], got shape {boxes.shape}")
    return boxes


def image_down_directions(frame: EgoFrame, pixels: np.ndarray, probe_distance_m: float = 3.0) -> np.ndarray:
    """(N, 2) unit image directions of world "down" (minus the ground normal) at ``pixels`` (N, 2).

    Why not simply image +y: Aria RGB images may be stored in sensor orientation (turned 90
    degrees, docs/capture-format.md) and the wearer's head rolls, so a person's feet can be at
    any side of the box. A point ``probe_distance_m`` along each pixel's ray and the same point
    10 cm lower are projected; their difference is the direction. Falls back to +y where the
    projection fails (the lower point leaves the field of view).
    """
    cam = frame.camera
    origins, directions = cam.pixel_to_ray(pixels)
    probe = origins + probe_distance_m * directions
    lower = probe - 0.1 * np.asarray(frame.ground_normal, dtype=np.float64)
    delta = cam.world_to_pixel(lower) - cam.world_to_pixel(probe)
    norm = np.linalg.norm(delta, axis=1, keepdims=True)
    ok = np.isfinite(norm[:, 0]) & (norm[:, 0] > 1e-9)
    out = np.tile([0.0, 1.0], (len(pixels), 1))
    out[ok] = delta[ok] / norm[ok]
    return out


def box_edge_points(boxes_xyxy: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """(N, 2) where a ray from each box centre along ``directions`` (N, 2) leaves the box (N, 4)."""
    centre = (boxes_xyxy[:, :2] + boxes_xyxy[:, 2:]) / 2.0
    half = (boxes_xyxy[:, 2:] - boxes_xyxy[:, :2]) / 2.0
    with np.errstate(divide="ignore"):
        steps = np.where(np.abs(directions) > 1e-12, half / np.abs(directions), np.inf)
    return centre + steps.min(axis=1, keepdims=True) * directions


def intersect_ground(origins: np.ndarray, directions: np.ndarray, normal: np.ndarray, offset: float,
                     max_distance_m: float) -> np.ndarray:
    """(N, 3) world points where rays (N, 3) + (N, 3) meet the plane ``n . x + d = 0``; NaN for rays
    parallel to or pointing away from it, from a camera below it, or meeting it farther than
    ``max_distance_m`` from the origin."""
    n = np.asarray(normal, dtype=np.float64)
    height = origins @ n + offset  # camera height above the plane
    along = directions @ n  # < 0: the ray goes down
    with np.errstate(divide="ignore", invalid="ignore"):
        t = -height / along
    ok = (height > 0) & (along < 0) & np.isfinite(t) & (t > 0) & (t <= max_distance_m)
    points = origins + t[:, None] * directions
    points[~ok] = np.nan
    return points


@dataclasses.dataclass(frozen=True)
class GroundContactConfig:
    """Settings of the weight-free SimpleBaseline roots (project choices, not in the paper)."""

    root_height_m: float = 0.9
    """Pelvis height above the ground: about 0.53 of stature (anthropometric tables) for a 1.70 m
    adult. A fixed height rather than one scaled with the box: the box's pixel height depends on
    distance, truncation and pose far more than on stature (1.50-1.98 m: +-0.13 m of root error)."""
    contact_offset_m: float = 0.1
    """The box's ground side is the *near* edge of the feet (the toes of the nearer foot, plus
    half a pixel of silhouette edge); the pelvis stands above their middle, about half a foot
    length farther from the camera. The root is moved this far along the horizontal viewing
    direction. Measured on the sample clips' true boxes: without it the roots are 0.16-0.21 m
    too near (median)."""
    max_distance_m: float = 20.0
    """Ground points farther than this from the camera are absurd for a person detected in a
    256-2880 px ego image (the EgoFormer BEV grid also ends at 20 m): NaN."""
    min_distance_m: float = 0.3
    """Ground points nearer than this (feet under the wearer) are NaN: a detection that close is
    the wearer's own body or a truncated box."""
    reject_truncated: bool = True
    """A box whose ground-contact side touches the image border (within ``border_margin_px``) has
    its feet cut off; its visible bottom is higher on the body, so the contact point would be
    too near. Such boxes get NaN (the tracker then falls back to the 2D cost)."""
    border_margin_px: float = 1.0
    """Margin of the border test (pixels; boxes are clipped at the pixel edge -0.5 / W - 0.5)."""


class GroundContactRootEstimator:
    """The ground-contact baseline's weight-free root: the box's ground contact on the ground plane,
    raised by the pelvis height (module docstring). Not the paper's SimpleBaseline (that is
    :class:`MonocularDepthRootEstimator`)."""

    name = "ground_contact"

    def __init__(self, config: GroundContactConfig | None = None) -> None:
        self.config = config or GroundContactConfig()

    def contact_points(self, frame: EgoFrame, boxes_xyxy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(contact pixels (N, 2), contact points in the world (N, 3), NaN where rejected)."""
        c = self.config
        boxes = check_boxes(boxes_xyxy)
        if len(boxes) == 0:
            return np.zeros((0, 2)), np.zeros((0, 3))
        centre = (boxes[:, :2] + boxes[:, 2:]) / 2.0
        pixels = box_edge_points(boxes, image_down_directions(frame, centre))
        origins, directions = frame.camera.pixel_to_ray(pixels)
        points = intersect_ground(origins, directions, frame.ground_normal, frame.ground_offset, c.max_distance_m)
        horizontal = points - origins
        horizontal -= np.outer(horizontal @ frame.ground_normal, frame.ground_normal)
        points[np.linalg.norm(horizontal, axis=1) < c.min_distance_m] = np.nan
        if c.reject_truncated:
            w, h, m = frame.camera.width, frame.camera.height, c.border_margin_px
            u, v = pixels[:, 0], pixels[:, 1]
            cut = (u <= -0.5 + m) | (u >= w - 0.5 - m) | (v <= -0.5 + m) | (v >= h - 0.5 - m)
            points[cut] = np.nan
        return pixels, points

    def estimate(self, frame: EgoFrame, boxes_xyxy: np.ndarray) -> np.ndarray:
        """boxes (N, 4) -> (N, 3) pelvis roots in the RGB camera frame; NaN rows where the contact
        ray misses the ground ahead, meets it absurdly far / near, or the feet are cut off."""
        _, contact = self.contact_points(frame, boxes_xyxy)
        n = np.asarray(frame.ground_normal, dtype=np.float64)
        away = contact - frame.camera.center
        away -= np.outer(away @ n, n)  # horizontal: along the ground
        away /= np.linalg.norm(away, axis=1, keepdims=True)  # contact >= min_distance_m away, or NaN
        roots_world = contact + self.config.contact_offset_m * away + self.config.root_height_m * n
        return frame.camera.world_to_camera(roots_world) if len(roots_world) else np.zeros((0, 3))


# =========================================================================== monocular depth
@runtime_checkable
class DepthModel(Protocol):
    def depth(self, image: np.ndarray) -> np.ndarray:
        """image (H, W, 3) uint8 RGB -> (H, W) float depth in metres (z along the optical axis;
        NaN or <= 0 where unknown)."""
        ...


@dataclasses.dataclass(frozen=True)
class OnnxDepthSettings:
    """Pre- and post-processing of an ONNX monocular depth network (defaults: the ImageNet
    normalisation that MiDaS / Depth-Anything style networks are trained with)."""

    mean: tuple[float, float, float] = (0.485, 0.456, 0.406)
    """Per-channel mean of the RGB input scaled to [0, 1] (ImageNet)."""
    std: tuple[float, float, float] = (0.229, 0.224, 0.225)
    """Per-channel standard deviation (ImageNet)."""
    output: str = "depth"
    """``"depth"`` (metric depth) or ``"inverse_depth"`` (disparity-like; depth = scale / output)."""
    scale: float = 1.0
    """Metres per output unit (``depth``) or the numerator of ``scale / output`` (``inverse_depth``)."""


class OnnxDepthModel:
    """A monocular depth network in an ONNX file, run by onnxruntime (CPU unless providers say).

    ``input_size`` (width, height) the network takes. Pre-processing: resize (bilinear), RGB to
    [0, 1], normalise (``settings.mean`` / ``std``), NCHW float32. Post-processing: output of shape
    (1, 1, h, w), (1, h, w) or (h, w), converted to metres (``settings.output`` / ``scale``) and
    resized back to the image (bilinear).
    """

    def __init__(self, path: str | Path, input_size: tuple[int, int], settings: OnnxDepthSettings | None = None,
                 providers: Sequence[str] = ("CPUExecutionProvider",)) -> None:
        import onnxruntime as ort  # imported here: only this model needs it

        self.path = Path(path)
        if not self.path.is_file():
            raise FileNotFoundError(f"{self.path}: ONNX depth model file not found")
        self.input_size = (int(input_size[0]), int(input_size[1]))
        if min(self.input_size) <= 0:
            raise ValueError(f"{self.path}: input_size must be positive (width, height), got {input_size}")
        self.settings = s = settings or OnnxDepthSettings()
        if s.output not in ("depth", "inverse_depth"):
            raise ValueError(f"OnnxDepthSettings.output must be 'depth' or 'inverse_depth', got {s.output!r}")
        try:
            self.session = ort.InferenceSession(str(self.path), providers=list(providers))
        except Exception as exc:  # onnxruntime raises its own exception types for bad files
            raise ValueError(f"{self.path}: cannot load ONNX model: {exc}") from None
        self.input_name = self.session.get_inputs()[0].name

    def preprocess(self, image: np.ndarray) -> np.ndarray:
        """(H, W, 3) uint8 RGB -> (1, 3, h, w) float32 network input."""
        image = np.asarray(image)
        if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
            raise ValueError(f"{self.path}: expected an (H, W, 3) uint8 RGB image, got {image.shape} {image.dtype}")
        resized = cv2.resize(image, self.input_size, interpolation=cv2.INTER_LINEAR).astype(np.float32) / 255.0
        resized = (resized - np.float32(self.settings.mean)) / np.float32(self.settings.std)
        return np.ascontiguousarray(resized.transpose(2, 0, 1)[None], dtype=np.float32)

    def depth(self, image: np.ndarray) -> np.ndarray:
        """(H, W, 3) uint8 RGB -> (H, W) float32 depth (metres), NaN where the output is not positive."""
        raw = np.asarray(self.session.run(None, {self.input_name: self.preprocess(image)})[0], dtype=np.float32)
        if raw.ndim == 4 and raw.shape[:2] == (1, 1):
            raw = raw[0, 0]
        elif raw.ndim == 3 and raw.shape[0] == 1:
            raw = raw[0]
        if raw.ndim != 2:
            raise ValueError(f"{self.path}: expected a (1, 1, h, w), (1, h, w) or (h, w) output, got {raw.shape}")
        s = self.settings
        with np.errstate(divide="ignore", invalid="ignore"):
            metres = s.scale * raw if s.output == "depth" else s.scale / raw
        metres = np.where(np.isfinite(metres) & (metres > 0), metres, np.nan).astype(np.float32)
        h, w = image.shape[:2]
        return cv2.resize(metres, (w, h), interpolation=cv2.INTER_LINEAR)


@dataclasses.dataclass(frozen=True)
class MonocularDepthConfig:
    """Settings of SimpleBaseline's depth roots. Defaults are the paper's (the mean depth inside the box)."""

    central_fraction: float = 1.0
    """Side of the region averaged, as a fraction of the box (1: the whole box, the paper's; 0.5 keeps
    the torso, away from the background around the limbs)."""
    statistic: str = "mean"
    """``"mean"`` (the paper's) or ``"median"`` (robust to background pixels in the box) of the region's depths."""
    half_body_depth_m: float = 0.0
    """Added to the depth: the map sees the front of the body, the pelvis is about half a torso
    (~0.1 m) deeper. 0: the paper's (none)."""
    upright_turns: int = 0
    """Quarter turns clockwise that make the RGB image upright before the depth network (depth
    networks are trained on upright photos): 1 for images in Aria sensor orientation (simulated
    clips), 0 for the release's upright images. The depth map is turned back."""


class MonocularDepthRootEstimator:
    """SimpleBaseline (paper sec. 5): root = ray(box centre) at the mean depth inside the box of a
    monocular depth map (``config``: region, statistic, offset; ``depth`` is z-depth, so the ray
    is scaled to that z)."""

    name = "simple_baseline"

    def __init__(self, model: DepthModel, config: MonocularDepthConfig | None = None) -> None:
        self.model = model
        self.config = config or MonocularDepthConfig()
        if self.config.statistic not in ("mean", "median"):
            raise ValueError(f"MonocularDepthConfig.statistic must be 'mean' or 'median', got {self.config.statistic!r}")
        self._cached: tuple[Path, np.ndarray] | None = None

    def depth_map(self, frame: EgoFrame) -> np.ndarray:
        """(H, W) depth of the frame's RGB image (cached for the last frame asked)."""
        if self._cached is not None and self._cached[0] == frame.rgb_path:
            return self._cached[1]
        bgr = cv2.imread(str(frame.rgb_path), cv2.IMREAD_COLOR)
        if bgr is None:
            raise CaptureFormatError(frame.rgb_path, "cannot be decoded as an image")
        turns = self.config.upright_turns % 4
        rgb = np.ascontiguousarray(np.rot90(bgr[:, :, ::-1], k=-turns))  # k < 0: clockwise
        depth = np.rot90(np.asarray(self.model.depth(rgb), dtype=np.float32), k=turns)
        if depth.shape != bgr.shape[:2]:
            raise ValueError(f"{frame.rgb_path}: depth model returned {depth.shape}, image is {bgr.shape[:2]}")
        self._cached = (frame.rgb_path, depth)
        return depth

    def estimate(self, frame: EgoFrame, boxes_xyxy: np.ndarray) -> np.ndarray:
        """boxes (N, 4) -> (N, 3) roots in the RGB camera frame; NaN where the central region
        holds no valid depth or the box centre cannot be unprojected."""
        boxes = check_boxes(boxes_xyxy)
        out = np.full((len(boxes), 3), np.nan)
        if len(boxes) == 0:
            return out
        depth = self.depth_map(frame)
        h, w = depth.shape
        centre = (boxes[:, :2] + boxes[:, 2:]) / 2.0
        half = (boxes[:, 2:] - boxes[:, :2]) / 2.0 * self.config.central_fraction
        rays = frame.camera.model.unproject(centre)
        for i in range(len(boxes)):
            x0, y0 = np.floor(centre[i] - half[i] + 0.5).astype(int)  # pixel centres inside the region
            x1, y1 = np.floor(centre[i] + half[i] + 0.5).astype(int)
            patch = depth[max(y0, 0):min(y1, h - 1) + 1, max(x0, 0):min(x1, w - 1) + 1]
            values = patch[np.isfinite(patch) & (patch > 0)]
            if values.size == 0 or not np.all(np.isfinite(rays[i])):
                continue
            stat = np.mean if self.config.statistic == "mean" else np.median
            z = float(stat(values)) + self.config.half_body_depth_m
            out[i] = rays[i] * (z / rays[i, 2])
        return out
