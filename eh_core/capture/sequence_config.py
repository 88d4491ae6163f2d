"""Per-sequence settings of the EgoHumans release: the official YAML configs
(``egohumans/configs/<scene>/<sequence>.yaml``, defaults in ``egohumans/configs/default.py``).

Only the keys that say which devices and cameras to use, and how to calibrate them, are read;
every other key of the file (BBOX, POSE2D, SMPL, ...) is the official pipeline's own tuning and
is ignored. A file sits in the sequence folder (``CLIP/*.yaml``) or is given explicitly
(``eh annotate --sequence-config FILE``).
"""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

from eh_core.capture._textio import read_text_file
from eh_core.capture.errors import CaptureFormatError

CONFIG_SUFFIXES = (".yaml", ".yml")
DEFAULT_ANCHOR = "aria01"  # official default.py: CALIBRATION.ANCHOR_EGO_CAMERA
_ARIA = re.compile(r"^aria\d{2,}$")
_CAM = re.compile(r"^cam\d{2,}$")


@dataclasses.dataclass(frozen=True)
class SequenceConfig:
    """The settings of one sequence (official key in brackets).

    invalid_arias   devices left out of every product (``INVALID_ARIAS``)
    invalid_exos    exo cameras left out of every product (``INVALID_EXOS``)
    manual_exo_cameras  exo cameras whose pose is ``colmap/workplace/camNN.npy`` (4x4 or 3x4
                    ``[R | t]`` of COLMAP world -> camera) instead of the COLMAP model
                    (``CALIBRATION.MANUAL_EXO_CAMERAS``)
    manual_intrinsics   camera -> the camera whose COLMAP intrinsics it borrows
                    (``CALIBRATION.MANUAL_INTRINSICS_OF_EXO_CAMERAS`` [i] ->
                    ``CALIBRATION.MANUAL_INTRINSICS_FROM_EXO_CAMERAS`` [i])
    anchor_ego_camera   the device whose world the official code works in
                    (``CALIBRATION.ANCHOR_EGO_CAMERA``, default ``aria01``)
    sequence        ``SEQUENCE`` ("" when absent);  path: the file read ("" for the defaults)
    """

    invalid_arias: tuple = ()
    invalid_exos: tuple = ()
    manual_exo_cameras: tuple = ()
    manual_intrinsics: dict = dataclasses.field(default_factory=dict)
    anchor_ego_camera: str = DEFAULT_ANCHOR
    sequence: str = ""
    path: str = ""

    def to_dict(self) -> dict:
        return {"invalid_arias": list(self.invalid_arias), "invalid_exos": list(self.invalid_exos),
                "manual_exo_cameras": list(self.manual_exo_cameras), "manual_intrinsics": dict(self.manual_intrinsics),
                "anchor_ego_camera": self.anchor_ego_camera, "sequence": self.sequence, "path": self.path}

    @classmethod
    def from_dict(cls, values: dict) -> SequenceConfig:
        values = dict(values or {})
        for key in ("invalid_arias", "invalid_exos", "manual_exo_cameras"):
            values[key] = tuple(values.get(key, ()))
        return cls(**values)


def _names(value, path: Path, key: str, pattern: re.Pattern, what: str) -> tuple:
    if value is None:
        return ()
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise CaptureFormatError(path, f"{key} must be a list of {what} names, got {value!r}")
    bad = [v for v in value if not pattern.match(v)]
    if bad:
        raise CaptureFormatError(path, f"{key}: {bad[0]!r} is not a {what} name ({pattern.pattern})")
    return tuple(value)


def read_sequence_config(path: str | Path) -> SequenceConfig:
    """Parse one official-style sequence YAML; CaptureFormatError (file, problem) when it is not
    YAML, not a mapping, or a read key has the wrong type."""
    import yaml

    path = Path(path)
    if not path.is_file():
        raise CaptureFormatError(path, "sequence config not found")
    try:
        data = yaml.safe_load(read_text_file(path))
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        raise CaptureFormatError(path, f"invalid YAML: {getattr(exc, 'problem', exc)}",
                                 mark.line + 1 if mark is not None else None) from None
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise CaptureFormatError(path, "must hold a YAML mapping (SEQUENCE, INVALID_ARIAS, ...)")
    calibration = data.get("CALIBRATION") or {}
    if not isinstance(calibration, dict):
        raise CaptureFormatError(path, "CALIBRATION must be a mapping")
    of = _names(calibration.get("MANUAL_INTRINSICS_OF_EXO_CAMERAS"), path,
                "CALIBRATION.MANUAL_INTRINSICS_OF_EXO_CAMERAS", _CAM, "camera")
    src = _names(calibration.get("MANUAL_INTRINSICS_FROM_EXO_CAMERAS"), path,
                 "CALIBRATION.MANUAL_INTRINSICS_FROM_EXO_CAMERAS", _CAM, "camera")
    if len(of) != len(src):
        raise CaptureFormatError(path, f"CALIBRATION.MANUAL_INTRINSICS_OF_EXO_CAMERAS has {len(of)} cameras, "
                                 f"MANUAL_INTRINSICS_FROM_EXO_CAMERAS {len(src)}; they pair up one to one")
    anchor = calibration.get("ANCHOR_EGO_CAMERA", DEFAULT_ANCHOR)
    if not isinstance(anchor, str) or not _ARIA.match(anchor):
        raise CaptureFormatError(path, f"CALIBRATION.ANCHOR_EGO_CAMERA must be a device name (ariaNN), got {anchor!r}")
    sequence = data.get("SEQUENCE", "")
    return SequenceConfig(
        invalid_arias=_names(data.get("INVALID_ARIAS"), path, "INVALID_ARIAS", _ARIA, "device"),
        invalid_exos=_names(data.get("INVALID_EXOS"), path, "INVALID_EXOS", _CAM, "camera"),
        manual_exo_cameras=_names(calibration.get("MANUAL_EXO_CAMERAS"), path, "CALIBRATION.MANUAL_EXO_CAMERAS",
                                  _CAM, "camera"),
        manual_intrinsics=dict(zip(of, src)),
        anchor_ego_camera=anchor,
        sequence=str(sequence) if sequence is not None else "",
        path=str(path),
    )


def find_sequence_config(capture_dir: str | Path) -> Path | None:
    """The YAML file in the sequence folder (``CLIP/*.yaml`` or ``*.yml``), None when there is
    none; two of them are an error naming both (which one applies would be a guess)."""
    capture_dir = Path(capture_dir)
    found = sorted(p for p in capture_dir.iterdir() if p.is_file() and p.suffix in CONFIG_SUFFIXES)
    if len(found) > 1:
        raise CaptureFormatError(capture_dir, f"two sequence configs: {found[0].name} and {found[1].name}; "
                                 "keep one, or pass one with --sequence-config")
    return found[0] if found else None


def check_against_capture(config: SequenceConfig, devices: list[str], cameras: list[str],
                          colmap_dir: Path) -> None:
    """The names the settings use must exist: the anchor a valid device (when the capture has
    devices), manual cameras and intrinsics donors valid cameras, each manual camera's
    ``camNN.npy`` present."""
    path = Path(config.path) if config.path else colmap_dir
    valid_devices = [d for d in devices if d not in config.invalid_arias]
    if devices and config.anchor_ego_camera not in valid_devices:
        raise CaptureFormatError(path, f"CALIBRATION.ANCHOR_EGO_CAMERA {config.anchor_ego_camera!r} is not a valid "
                                 f"device of the capture ({valid_devices})")
    valid_cams = [c for c in cameras if c not in config.invalid_exos]
    for cam in config.manual_exo_cameras:
        if cam not in valid_cams:
            raise CaptureFormatError(path, f"CALIBRATION.MANUAL_EXO_CAMERAS: {cam!r} is not a valid camera of the "
                                     f"capture ({valid_cams})")
        if not (colmap_dir / f"{cam}.npy").is_file():
            raise CaptureFormatError(colmap_dir / f"{cam}.npy", f"missing: {cam} is in CALIBRATION.MANUAL_EXO_CAMERAS")
    for cam, donor in config.manual_intrinsics.items():
        for name in (cam, donor):
            if name not in valid_cams:
                raise CaptureFormatError(path, f"CALIBRATION.MANUAL_INTRINSICS_*: {name!r} is not a valid camera "
                                         f"of the capture ({valid_cams})")
