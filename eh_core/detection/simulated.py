"""The detections a capture ships in ``estimates/detections.parquet`` (simulated for sample clips)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from eh_core.capture.estimates import Detections, read_detections
from eh_core.capture.manifest import ClipManifest


class SimulatedDetector:
    """Reads ``<capture>/estimates/detections.parquet`` (``CaptureFormatError`` naming the file
    when it is missing or malformed). The capture folder defaults to the manifest's ``root``."""

    def __init__(self, capture_dir: str | Path | None = None) -> None:
        self.capture_dir = Path(capture_dir) if capture_dir is not None else None
        self.source = "estimates/detections.parquet"

    def detect(self, manifest: ClipManifest, views: Sequence[str] | None = None) -> Detections:
        stored = read_detections(self.capture_dir or manifest.root)
        wanted = np.isin(stored.frame, np.asarray(manifest.frames, dtype=np.int64))
        if views is not None:
            wanted &= np.isin(stored.view, np.asarray(list(views), dtype=str))
        self.source = stored.source
        return Detections(
            view=stored.view[wanted], frame=stored.frame[wanted], box=stored.box[wanted],
            score=stored.score[wanted], source=stored.source, simulated=stored.simulated,
            parameters=stored.parameters,
        )
