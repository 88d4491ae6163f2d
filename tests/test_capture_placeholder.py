"""The placeholder clip in data_samples/: valid, tiny, and what capture_factory writes."""

from __future__ import annotations

from pathlib import Path

from capture_factory import write_capture
from eh_core.capture import discover_captures, read_manifest, read_mps_trajectory

DATA_SAMPLES = Path(__file__).resolve().parents[1] / "data_samples"
PLACEHOLDER = DATA_SAMPLES / "placeholder_tagging"


def test_placeholder_is_a_valid_tiny_capture():
    m = read_manifest(PLACEHOLDER)
    assert m.exo_cameras == ["cam01", "cam02"] and m.ego_devices == ["aria01"] and m.frames == [1, 2, 3]
    assert (m.clip, m.scene, m.split) == ("placeholder_tagging", "tagging", "train")
    assert set(zip(m.width.tolist(), m.height.tolist())) == {(64, 48), (48, 48)}
    assert m.has_colmap and m.has_mps == ["aria01"]
    assert "placeholder_tagging" in discover_captures(DATA_SAMPLES)
    size = sum(p.stat().st_size for p in PLACEHOLDER.rglob("*") if p.is_file())
    assert size < 200_000, size
    assert read_mps_trajectory(PLACEHOLDER / "ego" / "aria01" / "mps" / "closed_loop_trajectory.csv").num_rows == 101


def test_placeholder_text_files_are_what_the_factory_writes(tmp_path):
    fresh = write_capture(tmp_path / "placeholder_tagging").root
    texts = sorted(p.relative_to(PLACEHOLDER) for p in PLACEHOLDER.rglob("*") if p.suffix in {".txt", ".csv", ".jsonl", ".json"})
    assert len(texts) >= 10
    for relative in texts:  # JPEG bytes may differ between libjpeg builds; text must not
        assert (fresh / relative).read_text() == (PLACEHOLDER / relative).read_text(), relative
    images = {p.relative_to(PLACEHOLDER) for p in PLACEHOLDER.rglob("*.jpg")}
    assert images == {p.relative_to(fresh) for p in Path(fresh).rglob("*.jpg")} and len(images) == 15
