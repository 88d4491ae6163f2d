"""Reading captures in the EgoHumans layout (see docs/capture-format.md)."""

from eh_core.capture.errors import CaptureFormatError
from eh_core.capture.manifest import ClipManifest

__all__ = ["CaptureFormatError", "ClipManifest"]
