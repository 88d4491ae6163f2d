"""eh_core.storage: a storage root as a path or a URL, and writes that are whole or absent on
both (a local folder; fsspec's in-memory filesystem standing in for an object store)."""

from __future__ import annotations

import uuid
from pathlib import Path

import pytest
from upath import UPath

from eh_core.storage import atomic_writer, file_size, is_local, is_url, storage_location


def test_roots_are_paths_or_urls():
    assert is_url("s3://bucket/prefix") and is_url("memory://x")
    assert not is_url("/srv/nfs/products") and not is_url("relative/folder") and not is_url("file:///srv/x")
    assert isinstance(storage_location("s3://bucket/prefix"), UPath)
    assert storage_location("file:///srv/x") == Path("/srv/x")
    assert is_local(Path("/x")) and is_local(UPath("/x")) and not is_local(UPath("memory://x"))


def test_local_write_is_whole_or_absent(tmp_path):
    target = tmp_path / "a" / "b.bin"
    with atomic_writer(target) as handle:
        handle.write(b"first")
        assert not target.exists()  # nothing under the final name while it is being written
    assert target.read_bytes() == b"first" and file_size(target) == 5
    with pytest.raises(RuntimeError), atomic_writer(target) as handle:
        handle.write(b"half")
        raise RuntimeError("the writer failed")
    assert target.read_bytes() == b"first"  # the earlier file stays
    assert sorted(p.name for p in target.parent.iterdir()) == ["b.bin"]  # no temp file left


def test_object_store_write_is_one_whole_object_or_none():
    root = UPath(f"memory://eh-test-{uuid.uuid4().hex}")
    target = root / "camera_poses" / "clip_a.parquet"
    with atomic_writer(target) as handle:
        handle.write(b"x" * 1000)
        assert not target.exists()  # no partial object is ever listed
        assert not list(root.fs.find(root.path))
    assert target.read_bytes() == b"x" * 1000 and file_size(target) == 1000
    with pytest.raises(RuntimeError), atomic_writer(target) as handle:
        handle.write(b"half")
        raise RuntimeError("the writer failed")
    assert target.read_bytes() == b"x" * 1000
    assert [p.rsplit("/", 1)[-1] for p in root.fs.find(root.path)] == ["clip_a.parquet"]
