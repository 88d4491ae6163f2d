"""Where the project lives on disk, and how relative paths given by a user are resolved.

Rule (used by every resource and CLI command): a relative path is resolved against the
**project root** — the folder holding ``pyproject.toml`` and ``dagster.yaml`` — not against
the current directory, so ``eh annotate`` and ``dagster dev`` mean the same folder whatever
directory they are started from. The root is ``$EH_PROJECT_ROOT`` when set, else the source
checkout this package was imported from (the editable install ``make`` does), else the CWD
(a non-editable install, where there is no checkout to find).
"""

from __future__ import annotations

import os
from pathlib import Path

_CHECKOUT = Path(__file__).resolve().parents[1]


def project_root() -> Path:
    """The project root (absolute); see the module docstring for the lookup order."""
    override = os.environ.get("EH_PROJECT_ROOT")
    if override:
        return Path(override).expanduser().resolve()
    if (_CHECKOUT / "pyproject.toml").is_file() and (_CHECKOUT / "eh_assets").is_dir():
        return _CHECKOUT
    return Path.cwd().resolve()


def resolve_path(path: str | os.PathLike[str]) -> Path:
    """``path`` made absolute: ``~`` expanded, relative paths taken from :func:`project_root`."""
    p = Path(path).expanduser()
    return p if p.is_absolute() else (project_root() / p)


def default_dagster_home() -> Path:
    """``$DAGSTER_HOME`` when set, else ``<project root>/.dagster``."""
    env = os.environ.get("DAGSTER_HOME")
    return resolve_path(env) if env else project_root() / ".dagster"
