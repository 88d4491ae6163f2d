"""Storage roots that are a filesystem path or a URL, and atomic writes on both.

A root is a local or shared path (NFS, Lustre: what Slurm clusters mount on every node) or a URL
``scheme://...`` that fsspec knows (``s3://bucket/prefix`` through s3fs), handled as a
``universal-pathlib`` ``UPath``. Object-store settings come from the environment as fsspec and
botocore read them (``AWS_ACCESS_KEY_ID``, ``AWS_SECRET_ACCESS_KEY``, ``AWS_ENDPOINT_URL`` or
``FSSPEC_S3_ENDPOINT_URL``), so every worker finds the same bucket without any file of ours.

:func:`atomic_writer` never leaves part of a file where a reader looks: on a filesystem the bytes
go to a temporary file in the target's folder, fsynced, then ``os.replace`` moves it into place;
on an object store they are buffered and sent as one object (one PUT; s3fs sends a multipart
upload above its block size, which S3 also shows only once it is complete), so a listing never
holds a partial product and a failed write leaves the earlier object as it was.
"""

from __future__ import annotations

import os
import re
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Union

from upath import UPath

_URL = re.compile(r"^[A-Za-z][A-Za-z0-9+.-]*://")
LOCAL_PROTOCOLS = ("", "file", "local")
SPOOL_BYTES = 64 * 2**20  # object-store writes: buffered in memory up to this, then in a temp file

StoragePath = Union[Path, UPath]


def is_url(root: str | os.PathLike[str]) -> bool:
    """True for ``scheme://...`` other than ``file://`` (a URL fsspec resolves), False for a path."""
    text = os.fspath(root)
    return bool(_URL.match(text)) and not text.startswith("file://")


def is_local(path: StoragePath) -> bool:
    """True when ``path`` is on a filesystem this process can ``os.replace`` in."""
    return not isinstance(path, UPath) or getattr(path, "protocol", "") in LOCAL_PROTOCOLS


def storage_location(root: str | os.PathLike[str]) -> StoragePath:
    """``root`` as a path object: a ``UPath`` for a URL, a plain ``Path`` otherwise (not resolved)."""
    if is_url(root):
        return UPath(os.fspath(root))
    text = os.fspath(root)
    return Path(text.removeprefix("file://"))


@contextmanager
def atomic_writer(path: StoragePath) -> Iterator[IO[bytes]]:
    """A binary handle whose bytes become ``path`` only when the ``with`` body ends without an
    exception (see the module docstring); on an exception nothing new is left behind."""
    if is_local(path):
        path = Path(os.fspath(path))
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        try:
            with os.fdopen(fd, "wb") as handle:
                yield handle
                handle.flush()
                os.fsync(handle.fileno())
            os.replace(tmp_name, path)
        except BaseException:
            Path(tmp_name).unlink(missing_ok=True)
            raise
        return
    with tempfile.SpooledTemporaryFile(max_size=SPOOL_BYTES) as buffer:
        yield buffer  # type: ignore[misc]
        buffer.seek(0)
        path.fs.pipe_file(path.path, buffer.read())  # one object, sent whole


def file_size(path: StoragePath) -> int:
    """Size in bytes of the file or object at ``path``."""
    return int(path.stat().st_size)
