"""Loading the release's pickles (``.pkl`` transforms, ``processed_data/**/*.npy`` object
arrays) without running code: a pickle may name any callable, so only the classes that plain
containers of numpy arrays need are accepted."""

from __future__ import annotations

import io
import pickle
from pathlib import Path

import numpy as np

_ALLOWED = {
    ("numpy.core.multiarray", "_reconstruct"), ("numpy._core.multiarray", "_reconstruct"),
    ("numpy", "ndarray"), ("numpy", "dtype"), ("numpy.core.multiarray", "scalar"),
    ("numpy._core.multiarray", "scalar"), ("collections", "OrderedDict"),
}


class _SafeUnpickler(pickle.Unpickler):
    def find_class(self, module: str, name: str):
        if (module, name) in _ALLOWED:
            return super().find_class(module, name)
        raise pickle.UnpicklingError(f"refusing to load {module}.{name} (only containers of numpy arrays are read)")


def load_pickle(data: bytes):
    """Unpickle ``data`` accepting only dicts, lists, numbers, strings and numpy arrays."""
    return _SafeUnpickler(io.BytesIO(data)).load()


def load_npy(path: str | Path):
    """``np.load(path, allow_pickle=True)`` without running code: a numeric ``.npy`` is read
    as usual; an object array (the release's lists / dicts, ``np.save(..., allow_pickle=True)``)
    through the restricted unpickler. Returns the array (``.item()`` / ``.tolist()`` as the
    official loaders do is the caller's)."""
    with open(path, "rb") as f:
        version = np.lib.format.read_magic(f)
        read_header = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
        _shape, _fortran, dtype = read_header(f)
        if not dtype.hasobject:
            f.seek(0)
            return np.load(f, allow_pickle=False)
        return load_pickle(f.read())
