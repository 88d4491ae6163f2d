"""The one error type for malformed capture input."""

from __future__ import annotations

from pathlib import Path


class CaptureFormatError(ValueError):
    """Input on disk is not a valid capture: names the file, the line (when known) and the problem."""

    def __init__(self, path: str | Path, problem: str, line: int | None = None) -> None:
        self.path = Path(path)
        self.line = line
        self.problem = problem
        where = f"{self.path}:{line}" if line is not None else str(self.path)
        super().__init__(f"{where}: {problem}")
