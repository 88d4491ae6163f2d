"""ClipManifest: what a capture folder holds (cameras, streams, frames, wearers, split)."""

from __future__ import annotations

import dataclasses

import numpy as np

from eh_core.products import Product


@dataclasses.dataclass(frozen=True)
class ClipManifest(Product):
    """One row per view (an exo camera, or one stream of an Aria device).

    Columns (V views):
        view        (V,) str   view id: ``"cam01"`` for exo, ``"aria01/rgb"`` for an ego stream
        device      (V,) str   ``"cam01"`` or ``"aria01"``
        kind        (V,) str   ``"exo"`` or ``"ego"``
        stream      (V,) str   ``""`` for exo, ``"rgb"``, ``"left"`` or ``"right"`` for ego
        width       (V,) int   image width in pixels
        height      (V,) int   image height in pixels
        num_images  (V,) int   images found for this view
        image_dir   (V,) str   folder of the images, relative to the capture root
    Attributes:
        clip        partition key (slug)
        root        absolute path of the capture folder when it was read
        scene       activity (``tagging``, ``fencing``, ...) or ``""`` when unknown
        split       ``"train"`` or ``"test"``
        fps         frame rate shared by all views (Hz)
        frames      frame indices present in every view, ascending (the images are ``%05d.jpg``)
        timestamps_s  time of each frame in seconds (``frames`` order)
        wearers     ego device -> person id (the wearer of those glasses)
        has_colmap  whether ``colmap/workplace`` holds a solved reconstruction
        has_mps     ego devices with MPS output (``closed_loop_trajectory.csv``)
        has_gt      whether ``gt/`` holds ground truth
        simulated   names of inputs produced by a simulator (e.g. ``["detections", "keypoints2d"]``)
        extra_images  view -> number of images for frames the calib files do not have (ignored,
                    as the official code ignores them; ``read_manifest`` logs a warning)
        sequence_config  the sequence's settings (``SequenceConfig.to_dict``: invalid_arias,
                    invalid_exos, manual_exo_cameras, manual_intrinsics, anchor_ego_camera, ...)
        aria_orientation  how the Aria images are stored: ``"upright"`` (the release: the
                    sensor image turned 90 degrees clockwise) or ``"sensor"``; the calib files
                    always hold the sensor lens (``eh_core.cameras.orientation``)
        bad_images  image path (relative to the capture root) -> why it is bad (empty, truncated,
                    wrong size, ...); their frames are not in ``frames`` (``read_manifest``)
    """

    SCHEMA_VERSION = 1

    view: np.ndarray
    device: np.ndarray
    kind: np.ndarray
    stream: np.ndarray
    width: np.ndarray
    height: np.ndarray
    num_images: np.ndarray
    image_dir: np.ndarray
    clip: str
    root: str
    scene: str
    split: str
    fps: float
    frames: list
    timestamps_s: list
    wearers: dict
    has_colmap: bool
    has_mps: list
    has_gt: bool
    simulated: list
    bad_images: dict = dataclasses.field(default_factory=dict)
    extra_images: dict = dataclasses.field(default_factory=dict)
    sequence_config: dict = dataclasses.field(default_factory=dict)
    aria_orientation: str = "sensor"

    @property
    def exo_cameras(self) -> list[str]:
        return [str(v) for v, k in zip(self.view, self.kind) if k == "exo"]

    @property
    def ego_devices(self) -> list[str]:
        return sorted({str(d) for d, k in zip(self.device, self.kind) if k == "ego"})
