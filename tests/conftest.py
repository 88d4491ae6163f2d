"""Shared test fixtures: where the real public datasets and the sample clips live."""

from __future__ import annotations

from pathlib import Path

import pytest

PROJECT_ROOT = Path(__file__).resolve().parents[1]
REALDATA = PROJECT_ROOT.parent / "shared" / "realdata"
DATA_SAMPLES = PROJECT_ROOT / "data_samples"


@pytest.fixture(scope="session")
def realdata() -> Path:
    """``../shared/realdata`` (read-only); tests that need it skip with a reason when absent."""
    if not REALDATA.is_dir():
        pytest.skip(f"real public datasets not found at {REALDATA}")
    return REALDATA
