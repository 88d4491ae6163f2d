"""The release's device alignment: ``colmap/workplace/colmap_from_aria_transforms.pkl`` and
``aria_from_colmap_transforms.pkl``.

Each is a pickled dict ``{"aria01": (4, 4), ...}``: ``colmap_from_aria[d]`` maps points of device
``d``'s Aria (VIO) world into the COLMAP model's frame (a similarity: the model has its own
scale), ``aria_from_colmap[d]`` the inverse (official ``egohumans/lib/datasets/ego_exo_scene.py``,
``EgoExoScene.__init__``: ``primary_transform = colmap_from_aria[ANCHOR_EGO_CAMERA]``, each
device's ``coordinate_transform = inv(colmap_from_aria[d]) @ primary_transform``).

Pickles can run code when loaded, so they are read with an unpickler that accepts only plain
containers, numbers and numpy arrays.
"""

from __future__ import annotations

import pickle
import re
from pathlib import Path

import numpy as np

from eh_core.capture._textio import atomic_write_bytes
from eh_core.capture.errors import CaptureFormatError
from eh_core.capture.safe_pickle import load_pickle

COLMAP_FROM_ARIA = "colmap_from_aria_transforms.pkl"
ARIA_FROM_COLMAP = "aria_from_colmap_transforms.pkl"
_DEVICE = re.compile(r"^aria\d{2,}$")
# Two files that disagree by more than this (max |A @ B - I|) are not each other's inverse;
# float64 round trips of a similarity of scale ~1..100 stay below 1e-9.
INVERSE_TOLERANCE = 1e-6


def _read(path: Path) -> dict[str, np.ndarray]:
    try:
        data = load_pickle(path.read_bytes())
    except OSError as exc:
        raise CaptureFormatError(path, f"cannot read: {exc.strerror}") from None
    except Exception as exc:  # any unpickling problem: truncated, foreign classes, not a pickle
        raise CaptureFormatError(path, f"not a pickled dict of 4x4 arrays: {exc}") from None
    if not isinstance(data, dict) or not data:
        raise CaptureFormatError(path, "must hold a non-empty dict {'aria01': 4x4 array, ...}")
    out = {}
    for key, value in data.items():
        if not isinstance(key, str) or not _DEVICE.match(key):
            raise CaptureFormatError(path, f"key {key!r} is not a device name (ariaNN)")
        matrix = np.asarray(value, dtype=np.float64)
        if matrix.shape != (4, 4) or not np.all(np.isfinite(matrix)):
            raise CaptureFormatError(path, f"{key}: expected a finite 4x4 matrix, got shape {matrix.shape}")
        if np.abs(matrix[3] - [0, 0, 0, 1]).max() > 1e-9 or np.linalg.det(matrix[:3, :3]) <= 0:
            raise CaptureFormatError(path, f"{key}: not a similarity [[s R, t], [0, 0, 0, 1]]")
        sR = matrix[:3, :3]
        scale = np.cbrt(np.linalg.det(sR))
        if np.abs(sR @ sR.T / scale**2 - np.eye(3)).max() > 1e-4:
            raise CaptureFormatError(path, f"{key}: the 3x3 block is not a scaled rotation")
        out[key] = matrix
    return out


def read_alignment_files(workplace: str | Path) -> dict[str, np.ndarray] | None:
    """device -> (4, 4) ``colmap_from_aria`` (Aria world -> COLMAP), or None when neither file
    is there. Only one of the two, a device in one and not the other, or two matrices that are
    not each other's inverse: CaptureFormatError naming the file."""
    workplace = Path(workplace)
    forward, backward = workplace / COLMAP_FROM_ARIA, workplace / ARIA_FROM_COLMAP
    if not forward.exists() and not backward.exists():
        return None
    for path, other in ((forward, backward), (backward, forward)):
        if not path.exists():
            raise CaptureFormatError(path, f"missing: {other.name} is there, the release has both")
    colmap_from_aria, aria_from_colmap = _read(forward), _read(backward)
    if set(colmap_from_aria) != set(aria_from_colmap):
        raise CaptureFormatError(backward, f"devices {sorted(aria_from_colmap)} differ from {forward.name}'s "
                                 f"{sorted(colmap_from_aria)}")
    for device, matrix in colmap_from_aria.items():
        off = float(np.abs(aria_from_colmap[device] @ matrix - np.eye(4)).max())
        if off > INVERSE_TOLERANCE:
            raise CaptureFormatError(backward, f"{device}: not the inverse of {forward.name}'s matrix "
                                     f"(max |A B - I| = {off:.3g})")
    return colmap_from_aria


def write_alignment_files(workplace: str | Path, colmap_from_aria: dict[str, np.ndarray]) -> None:
    """Write both files (plain dicts of float64 4x4 arrays, as the release has them; atomic)."""
    workplace = Path(workplace)
    forward = {d: np.asarray(m, dtype=np.float64) for d, m in sorted(colmap_from_aria.items())}
    backward = {d: np.linalg.inv(m) for d, m in forward.items()}
    atomic_write_bytes(workplace / COLMAP_FROM_ARIA, pickle.dumps(forward, protocol=4))
    atomic_write_bytes(workplace / ARIA_FROM_COLMAP, pickle.dumps(backward, protocol=4))
