"""The release's own device alignment (``colmap_from_aria_transforms.pkl``), used where a
capture has it, and how far our alignment lands from it.

``colmap_from_aria[d]`` maps device ``d``'s VIO world into the COLMAP model; the solver's
``S_vio_sfm[d]`` is its inverse. The comparison maps each of the device's RGB camera centres from
its VIO world into the model by the file and back by ours: a perfect agreement returns every
centre where it was, so the distances are in metres of the (metric) VIO world.
"""

from __future__ import annotations

import numpy as np

from eh_core.calibration.alignment import Similarity
from eh_core.calibration.settings import CameraPosesError

# WARN bar of the agreement check: the official alignment is itself a Procrustes fit of camera
# centres; beyond 5 cm the two put a wearer's head in visibly different places.
AGREEMENT_POSITION_M = 0.05


def file_alignments(colmap_from_aria: dict, devices: list, anchor: str, path) -> dict:
    """device -> ``S_vio_sfm`` (Similarity, model -> VIO world) from the file; every device of
    the clip, and the anchor, must be in it (CameraPosesError naming the file)."""
    missing = [d for d in [*devices, anchor] if d not in colmap_from_aria]
    if missing and devices:
        raise CameraPosesError(f"{path}: no transform for {missing[0]} (holds {sorted(colmap_from_aria)})")
    return {d: Similarity.from_matrix(colmap_from_aria[d]).inverse() for d in devices}


def agreement(ours: Similarity, theirs: Similarity, centres_vio: np.ndarray) -> dict:
    """Figures of how far ``ours`` (S_vio_sfm) lands from ``theirs``: ``position_error_m_median``,
    ``position_error_m_max`` over ``centres_vio`` (T, 3), ``rotation_error_deg``, ``scale_ratio``."""
    round_trip = ours @ theirs.inverse()  # VIO -> model (file) -> VIO (ours): identity when they agree
    moved = round_trip.apply(np.asarray(centres_vio, dtype=np.float64).reshape(-1, 3))
    distance = np.linalg.norm(moved - centres_vio, axis=1)
    cos = (np.trace(round_trip.R) - 1.0) / 2.0
    return {"position_error_m_median": float(np.median(distance)) if distance.size else float("nan"),
            "position_error_m_max": float(distance.max()) if distance.size else float("nan"),
            "rotation_error_deg": float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))),
            "scale_ratio": float(round_trip.scale)}
