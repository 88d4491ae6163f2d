"""MOTChallenge (MOT17) text files: ``gt/gt.txt``, tracker results, ``seqinfo.ini``.

One box per line, comma-separated, frames 1-based, boxes ``left, top, width, height`` in
pixels (MOTChallenge, Milan et al. 2016, "MOT16: A Benchmark for Multi-Object Tracking"):

* ground truth, 9 values: ``frame, id, left, top, width, height, conf, class, visibility`` —
  ``conf`` is the "consider" flag (0 = ignore this box), ``class`` 1 is pedestrian,
  ``visibility`` in [0, 1];
* tracker results (and detections), 10 values: ``frame, id, left, top, width, height, conf,
  x, y, z`` — the world coordinates are unused in 2D (``-1``); there is no class or visibility.
"""

from __future__ import annotations

import configparser
import dataclasses
from pathlib import Path

import numpy as np

from eh_core.capture._textio import atomic_write_text, format_float
from eh_core.capture.errors import CaptureFormatError
from eh_core.products import Product

GT_COLUMNS = ("frame", "id", "left", "top", "width", "height", "conf", "class", "visibility")
RESULT_COLUMNS = ("frame", "id", "left", "top", "width", "height", "conf", "x", "y", "z")
SEQINFO_INTS = ("frameRate", "seqLength", "imWidth", "imHeight")


@dataclasses.dataclass(frozen=True)
class MotSequence(Product):
    """The boxes of one MOT file (N rows, in file order).

    frames      (N,) int64    1-based frame index
    ids         (N,) int64    track / object id
    boxes_ltwh  (N, 4) f8     left, top, width, height (pixels)
    conf        (N,) f8       detection confidence; in ground truth the 0/1 "consider" flag
    classes     (N,) int64    object class (1 = pedestrian); -1 in tracker results
    visibility  (N,) f8       visible fraction in [0, 1]; NaN in tracker results
    """

    SCHEMA_VERSION = 1

    frames: np.ndarray
    ids: np.ndarray
    boxes_ltwh: np.ndarray
    conf: np.ndarray
    classes: np.ndarray
    visibility: np.ndarray

    def select(self, mask: np.ndarray) -> "MotSequence":
        """The rows where ``mask`` (N,) is true (or the given row indices)."""
        return MotSequence(*(getattr(self, f.name)[mask] for f in dataclasses.fields(self)))


def read_mot_file(path: str | Path, kind: str = "auto") -> MotSequence:
    """Parse a MOT text file. ``kind``: ``"gt"`` (9 values a line), ``"result"`` (10), or
    ``"auto"`` (decided by the first line). Empty files give zero rows. Errors name the line."""
    path = Path(path)
    if kind not in ("auto", "gt", "result"):
        raise ValueError(f"kind must be 'auto', 'gt' or 'result', got {kind!r}")
    if not path.is_file():
        raise CaptureFormatError(path, "MOT file not found")
    numbered = [
        (number, text) for number, text in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1)
        if text.strip()
    ]
    if kind == "auto" and numbered:
        count = len(numbered[0][1].split(","))
        if count not in (len(GT_COLUMNS), len(RESULT_COLUMNS)):
            raise CaptureFormatError(
                path, f"expected 9 (ground truth) or 10 (tracker result) values, found {count}", numbered[0][0]
            )
        kind = "gt" if count == len(GT_COLUMNS) else "result"
    width = len(GT_COLUMNS) if kind == "gt" else len(RESULT_COLUMNS)
    values = np.empty((len(numbered), width))
    for r, (number, text) in enumerate(numbered):
        fields = text.split(",")
        if len(fields) != width:
            raise CaptureFormatError(path, f"expected {width} comma-separated values ({kind}), found {len(fields)}", number)
        try:
            values[r] = [float(f) for f in fields]
        except ValueError:
            bad = next(f for f in fields if not _is_number(f))
            raise CaptureFormatError(path, f"value is not a number: {bad.strip()!r}", number) from None
    if not np.all(np.isfinite(values)):
        r = int(np.argwhere(~np.isfinite(values))[0, 0])
        raise CaptureFormatError(path, "value is not finite", numbered[r][0])
    for column, name in ((0, "frame"), (1, "id")):
        integral = values[:, column] == np.round(values[:, column])
        if not integral.all():
            raise CaptureFormatError(path, f"{name} is not an integer", numbered[int(np.argmin(integral))][0])
    if len(values) and values[:, 0].min() < 1:
        r = int(np.argmin(values[:, 0]))
        raise CaptureFormatError(path, f"frame {values[r, 0]:g} < 1 (MOT frames are 1-based)", numbered[r][0])
    n = len(values)
    gt = kind == "gt"
    return MotSequence(
        frames=values[:, 0].astype(np.int64),
        ids=values[:, 1].astype(np.int64),
        boxes_ltwh=values[:, 2:6].copy(),
        conf=values[:, 6].copy(),
        classes=values[:, 7].astype(np.int64) if gt else np.full(n, -1, dtype=np.int64),
        visibility=values[:, 8].copy() if gt else np.full(n, np.nan),
    )


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def write_mot_file(path: str | Path, sequence: MotSequence, kind: str = "result") -> Path:
    """Write ``sequence`` as a MOT file (``"gt"``: 9 values, ``"result"``: 10 with x, y, z = -1).
    Numbers are written so they read back exactly. Atomic."""
    if kind not in ("gt", "result"):
        raise ValueError(f"kind must be 'gt' or 'result', got {kind!r}")
    lines = []
    for i in range(sequence.num_rows):
        head = [str(int(sequence.frames[i])), str(int(sequence.ids[i]))]
        box = [format_float(v) for v in sequence.boxes_ltwh[i]]
        if kind == "gt":
            if not np.isfinite(sequence.visibility[i]):
                raise ValueError(f"row {i}: ground truth needs a visibility, got NaN")
            tail = [format_float(sequence.conf[i]), str(int(sequence.classes[i])), format_float(sequence.visibility[i])]
        else:
            tail = [format_float(sequence.conf[i]), "-1", "-1", "-1"]
        lines.append(",".join(head + box + tail))
    return atomic_write_text(path, "".join(line + "\n" for line in lines))


def read_seqinfo(path: str | Path) -> dict:
    """``seqinfo.ini`` ``[Sequence]`` section as a dict; frameRate, seqLength, imWidth and
    imHeight as ints (e.g. ``{"name": "MOT17-02-FRCNN", "frameRate": 30, "seqLength": 600, ...}``)."""
    path = Path(path)
    if not path.is_file():
        raise CaptureFormatError(path, "seqinfo.ini not found")
    parser = configparser.ConfigParser()
    parser.optionxform = str  # keep MOT's camelCase keys
    try:
        parser.read_string(path.read_text(encoding="utf-8"), source=str(path))
    except configparser.Error as exc:
        raise CaptureFormatError(path, f"not an ini file: {exc}", getattr(exc, "lineno", None)) from None
    if "Sequence" not in parser:
        raise CaptureFormatError(path, "no [Sequence] section")
    info: dict = dict(parser["Sequence"])
    for key in SEQINFO_INTS:
        if key not in info:
            raise CaptureFormatError(path, f"[Sequence] lacks {key}")
        try:
            info[key] = int(info[key])
        except ValueError:
            raise CaptureFormatError(path, f"{key} is not an integer: {info[key]!r}") from None
    return info
