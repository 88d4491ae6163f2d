"""The capture simulator: synthetic EgoHumans-layout captures with exact ground truth.

``synthesize(out_dir, scene, seed, ...)`` writes one capture (images, Aria calibrations and VIO,
simulated detector / 2D-pose outputs, ground truth); see docs/synth.md. The people (bodies,
motion, joints) come from ``eh_core.synth.people``; the rest lives in this package.

``synthesize`` is resolved lazily so that importing a submodule (e.g. ``eh_core.synth.people``)
does not pull in the renderer.
"""

from __future__ import annotations

from typing import Any

__all__ = ["synthesize"]


def __getattr__(name: str) -> Any:
    if name == "synthesize":
        from eh_core.synth.capture import synthesize

        return synthesize
    raise AttributeError(f"module 'eh_core.synth' has no attribute {name!r}")
