"""Small helpers shared by the capture readers and writers: atomic writes, numeric tokens."""

from __future__ import annotations

import math
import os
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from eh_core.capture.errors import CaptureFormatError


def atomic_write_text(path: str | os.PathLike[str], text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` through a temp file in the same folder + ``os.replace``.

    A reader never sees a half-written file: either the old content or the new one. The parent
    folder is created when missing.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="\n") as f:
            f.write(text)
        os.chmod(tmp, 0o644)  # mkstemp makes private files; captures are ordinary files
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> Path:
    """``atomic_write_text`` for bytes: a temp file in the same folder + ``os.replace``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def read_text_file(path: Path) -> str:
    """The UTF-8 text of ``path``; CaptureFormatError naming the file for bytes that are not
    UTF-8 (with the offset of the first bad byte) or a file that cannot be read."""
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise CaptureFormatError(path, f"cannot read: {exc.strerror}") from None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise CaptureFormatError(
            path, f"not UTF-8 text: byte 0x{data[exc.start]:02x} at offset {exc.start}",
            data.count(b"\n", 0, exc.start) + 1,
        ) from None


def format_float(value: float) -> str:
    """Shortest text that reads back as exactly the same float64 (``repr``), ints without ``.0``."""
    value = float(value)
    if math.isfinite(value) and value.is_integer() and abs(value) < 1e15:
        return str(int(value))
    return repr(value)


def parse_floats(
    tokens: Sequence[str], path: Path, line: int, what: str, *, finite: bool = True
) -> np.ndarray:
    """Tokens -> float64 array; a token that is not a number raises naming file, line and token."""
    try:
        out = np.array([float(token) for token in tokens], dtype=np.float64)
    except ValueError:
        i = next(i for i, token in enumerate(tokens) if not _is_float(token))
        raise CaptureFormatError(
            path, f"{what}: value {i + 1} is not a number: {tokens[i]!r}", line
        ) from None
    if finite and not np.isfinite(out).all():
        i = int(np.argmin(np.isfinite(out)))
        raise CaptureFormatError(path, f"{what}: value {i + 1} is not finite: {tokens[i]!r}", line)
    return out


def _is_float(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


def parse_int(token: str, path: Path, line: int, what: str) -> int:
    """One integer token (``"7"``; ``"7.0"`` is refused) within int64, or a CaptureFormatError."""
    try:
        value = int(token)
    except ValueError:
        raise CaptureFormatError(path, f"{what} is not an integer: {token!r}", line) from None
    if not -(2**63) <= value < 2**63:  # ids go into int64 arrays
        raise CaptureFormatError(path, f"{what} is out of range: {token!r}", line)
    return value
