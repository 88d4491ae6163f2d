"""Cameras of a synthetic capture: the static exo ring and the Aria glasses of every wearer.

Exo cameras are GoPro-like Kannala-Brandt fisheyes (``OpenCVFisheyeCamera``, COLMAP
``OPENCV_FISHEYE``) on a ring around the play area at 1-3 m height, looking at the centre.

Aria glasses carry three cameras with the real Aria geometry: the calibration of a real device
(Project Aria MPS sample, ``online_calibration.jsonl``: camera-rgb 2880x2880, camera-slam-left
and -right 640x480, model FisheyeRadTanThinPrism) with small per-device perturbations, scaled
down to the preset's resolution with ``AriaFisheye624Camera.scaled`` (f, cu, cv scale with the
image; k, p, s are dimensionless: the tangential and thin-prism terms act on the radially
distorted point in normalised coordinates, see ``eh_core.cameras.fisheye624``).

The glasses sit on the head with a fixed ``T_head_device`` (``head_from_device``): the rgb
camera looks exactly along the gaze, the glasses are level (the device's +x axis, gravity on a
worn Aria, points as far down the head as the rgb axis allows) and the midpoint of the two
SLAM cameras sits at the head frame's origin (the glasses' bridge). The device frame is the
camera-slam-left frame, as in Aria's own calibration. Images are stored in sensor orientation
(docs/capture-format.md), so, as on a real Aria, the rgb image is upright after turning it 90
degrees clockwise and the SLAM cameras look out to the left and right.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.spatial.transform import Rotation

from eh_core.cameras import AriaFisheye624Camera, OpenCVFisheyeCamera
from eh_core.cameras.transforms import invert_rigid, look_at

ARIA_STREAMS = ("rgb", "left", "right")

# Real calibration of one Aria device: first record of the Project Aria MPS sample
# (facebookresearch/projectaria_tools data/gen1/mps_sample/trajectory/online_calibration.jsonl,
# Apache-2.0; tests/core/test_synth_capture.py checks these against ../shared/realdata).
# stream: (label, native width, native height, 15 params, translation, quaternion w, x, y, z)
ARIA_REFERENCE_CALIBRATION = {
    "rgb": (
        "camera-rgb", 2880, 2880,
        (1220.01943882295, 1461.091249679011, 1447.087207987354, 0.411035882200732,
         -0.456468282322496, 0.038303075146701, 1.298336637403988, -1.770471163632234,
         0.654993502244781, -7.9203062637e-05, 4.4207001233e-05, -0.000587384169463,
         0.00056439365081, 0.000515794638327, 0.000235027249453),
        (-0.004005868551322, -0.011869797002275, -0.004418150827837),
        (0.941575995616059, 0.332483969508643, 0.03396860324855, 0.041655593774964),
    ),
    "left": (
        "camera-slam-left", 640, 480,
        (241.74642944335938, 320.6287536621094, 242.64068603515625, -0.02694184333086,
         0.103186674416065, -0.072545729577541, 0.01231786981225, 0.001513113966211,
         -0.000479895825264, 0.001933769090101, 0.001900697243399, -0.003100696252658,
         -0.000324406602885, -0.002613446209579, 1.6337084161e-05),
        (3.291e-12, 2.4556e-11, -1.92609e-10),
        (1.0, -4.58904836913701e-19, -1.32096155584369e-19, 0.0),
    ),
    "right": (
        "camera-slam-right", 640, 480,
        (242.03497314453125, 319.0967712402344, 240.99874877929688, -0.026240244507789,
         0.100680634379386, -0.069463707506656, 0.010857532732188, 0.001745530636981,
         -0.000472591840662, 0.000773021602071, 0.000754639913793, -0.001682649832218,
         9.2571652203e-05, -0.000254533981205, -1.8594642824e-05),
        (0.00592838378065, -0.107945153651046, -0.085453138604566),
        (0.776912769511243, 0.628343677022242, -0.001549350459298, 0.039854380307449),
    ),
}

# Device-to-device spread of factory calibrations (1 sigma): focal length 0.3 %, principal
# point 2 native pixels, camera mounting 0.5 mm and 0.1 deg. The first device of a clip keeps
# the reference values exactly.
_CALIB_SPREAD = dict(focal=0.003, centre_px=2.0, translation_m=0.0005, rotation_deg=0.1)


@dataclasses.dataclass(frozen=True)
class SizePreset:
    """Image resolutions of one size preset (``synthesize(size=...)``).

    exo_width, exo_height  exo (GoPro-like) images, 16:9
    rgb_size               Aria rgb images (square, scaled from 2880)
    slam_scale             Aria SLAM images: 640x480 times this
    jpeg_quality           cv2 JPEG quality of every image
    """

    name: str
    exo_width: int
    exo_height: int
    rgb_size: int
    slam_scale: float
    jpeg_quality: int

    @property
    def slam_size(self) -> tuple[int, int]:
        return round(640 * self.slam_scale), round(480 * self.slam_scale)


SIZE_PRESETS = {
    # tests: a few thousand pixels per view
    "tiny": SizePreset("tiny", 192, 108, 96, 0.15, 80),
    # the committed sample clips (size budget: docs/synth.md)
    "sample": SizePreset("sample", 576, 324, 256, 0.3, 75),
    # benchmarks: larger images, generated on demand
    "bench": SizePreset("bench", 960, 540, 576, 0.5, 85),
    # the EgoHumans release's own sizes: GoPro exo 3840x2160, Aria RGB 1408x1408, SLAM 640x480
    # (benchmarks/pipeline_scale.py costs the image-bound stages on a short clip of it)
    "full": SizePreset("full", 3840, 2160, 1408, 1.0, 90),
}


def size_preset(name: str) -> SizePreset:
    if name not in SIZE_PRESETS:
        raise ValueError(f"unknown size preset {name!r}; expected one of {sorted(SIZE_PRESETS)}")
    return SIZE_PRESETS[name]


def _pose(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


# --------------------------------------------------------------------------- exo


@dataclasses.dataclass(frozen=True)
class ExoCamera:
    """One static camera: ``name`` (``cam01``), its lens and its true pose."""

    name: str
    model: OpenCVFisheyeCamera
    T_world_cam: np.ndarray  # (4, 4)

    @property
    def T_cam_world(self) -> np.ndarray:
        return invert_rigid(self.T_world_cam)


def gopro_fisheye(rng: np.random.Generator, width: int, height: int) -> OpenCVFisheyeCamera:
    """A GoPro-like wide lens: horizontal field of view 110-125 deg, mild Kannala-Brandt terms."""
    dist = np.array([0.035, -0.006, 0.002, -0.0004]) * rng.uniform(0.7, 1.3, 4)
    half_fov = np.deg2rad(rng.uniform(110.0, 125.0) / 2.0)
    theta_d = half_fov * (1 + dist @ half_fov ** np.array([2, 4, 6, 8]))
    f = (width / 2.0) / theta_d * rng.uniform(0.995, 1.005, 2)  # fx, fy nearly equal
    cx = (width - 1) / 2.0 + rng.normal(0.0, 0.01 * width)
    cy = (height - 1) / 2.0 + rng.normal(0.0, 0.01 * height)
    K = np.array([[f[0], 0.0, cx], [0.0, f[1], cy], [0.0, 0.0, 1.0]])
    return OpenCVFisheyeCamera(K, dist, width, height)


def place_exo_cameras(
    num: int, seed: int, preset: SizePreset, area_size_m: float = 8.0, wall_half_width_m: float = 7.0
) -> list[ExoCamera]:
    """``num`` (4-15) static cameras on a ring around the play area, looking in.

    Azimuths evenly spread with +-25 % jitter of the spacing, ring radius between the play
    area's edge + 1 m and the wall - 0.8 m, height 1-3 m, aim at a point near the centre at
    1 m height (+-0.6 m), roll +-3 deg.
    """
    if not 4 <= num <= 15:
        raise ValueError(f"exo cameras: 4 to 15 supported (EgoHumans uses 8-15), got {num}")
    rng = np.random.default_rng(np.random.SeedSequence([seed, 0xE70]))
    spacing = 2 * np.pi / num
    start = rng.uniform(0, 2 * np.pi)
    r_min, r_max = area_size_m / 2 + 1.0, wall_half_width_m - 0.8
    cameras = []
    for i in range(num):
        azimuth = start + i * spacing + rng.uniform(-0.25, 0.25) * spacing
        radius = rng.uniform(r_min, r_max)
        centre = np.array([radius * np.cos(azimuth), radius * np.sin(azimuth), rng.uniform(1.0, 3.0)])
        target = np.array([rng.normal(0, 0.6), rng.normal(0, 0.6), 1.0 + rng.normal(0, 0.2)])
        T = look_at(centre, target, np.deg2rad(rng.uniform(-3.0, 3.0)))
        model = gopro_fisheye(rng, preset.exo_width, preset.exo_height)
        cameras.append(ExoCamera(f"cam{i + 1:02d}", model, T))
    return cameras


# --------------------------------------------------------------------------- Aria


@dataclasses.dataclass(frozen=True)
class AriaRig:
    """The glasses of one wearer.

    device         ``aria01`` ...
    models         stream -> AriaFisheye624Camera at the preset's resolution
    native_params  stream -> (15,) calibration at the native resolution (what MPS would report)
    native_size    stream -> (width, height) native resolution
    T_device_cam   stream -> (4, 4) camera -> device (device = camera-slam-left frame)
    T_head_device  (4, 4) device -> head frame of the wearer (fixed mounting)
    """

    device: str
    models: dict
    native_params: dict
    native_size: dict
    T_device_cam: dict
    T_head_device: np.ndarray

    def T_world_cam(self, stream: str, T_world_head: np.ndarray) -> np.ndarray:
        """(..., 4, 4) camera -> world from the wearer's head pose(s)."""
        return T_world_head @ self.T_head_device @ self.T_device_cam[stream]

    def T_world_device(self, T_world_head: np.ndarray) -> np.ndarray:
        return T_world_head @ self.T_head_device


def _reference_T_device_cam(stream: str) -> np.ndarray:
    _, _, _, _, t, (w, x, y, z) = ARIA_REFERENCE_CALIBRATION[stream]
    return _pose(Rotation.from_quat([x, y, z, w]).as_matrix(), np.asarray(t))


def head_from_device(T_device_cam: dict) -> np.ndarray:
    """T_head_device of glasses worn upright.

    Rotation: the rgb optical axis is the gaze (head z), and the device's +x axis, which points
    along gravity on a worn Aria (the MPS sample's gravity reads +x in the device frame), is as
    close to head-down (head y) as that allows. Translation: the midpoint of the two SLAM
    cameras (the outer corners of the frame) is the head origin (the bridge).
    """
    z_head = T_device_cam["rgb"][:3, 2]  # rgb optical axis, device coordinates
    x_device = np.array([1.0, 0.0, 0.0])
    y_head = x_device - (x_device @ z_head) * z_head
    y_head /= np.linalg.norm(y_head)
    x_head = np.cross(y_head, z_head)
    R_head_device = np.stack([x_head, y_head, z_head], axis=1).T  # rows: head axes in device coords
    midpoint = 0.5 * (T_device_cam["left"][:3, 3] + T_device_cam["right"][:3, 3])
    return _pose(R_head_device, -R_head_device @ midpoint)


def aria_rig(device_index: int, seed: int, preset: SizePreset) -> AriaRig:
    """The glasses of wearer ``device_index`` (0-based): reference calibration for device 0,
    perturbed by the factory spread for the others, scaled to ``preset``."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, 0xA81A, device_index]))
    models, native_params, native_size, T_device_cam = {}, {}, {}, {}
    for stream in ARIA_STREAMS:
        _, width, height, params, _, _ = ARIA_REFERENCE_CALIBRATION[stream]
        p = np.array(params, dtype=np.float64)
        T = _reference_T_device_cam(stream)
        if device_index > 0:
            p[0] *= 1.0 + rng.normal(0.0, _CALIB_SPREAD["focal"])
            p[1:3] += rng.normal(0.0, _CALIB_SPREAD["centre_px"], 2)
            if stream != "left":  # the device frame is defined by camera-slam-left
                delta = Rotation.from_rotvec(np.deg2rad(rng.normal(0.0, _CALIB_SPREAD["rotation_deg"], 3)))
                T = _pose(delta.as_matrix() @ T[:3, :3], T[:3, 3] + rng.normal(0.0, _CALIB_SPREAD["translation_m"], 3))
        native = AriaFisheye624Camera(p, width, height)
        factor = preset.rgb_size / width if stream == "rgb" else preset.slam_scale
        models[stream] = native.scaled(factor)
        native_params[stream] = p
        native_size[stream] = (width, height)
        T_device_cam[stream] = T
    return AriaRig(
        device=f"aria{device_index + 1:02d}",
        models=models,
        native_params=native_params,
        native_size=native_size,
        T_device_cam=T_device_cam,
        T_head_device=head_from_device(T_device_cam),
    )
