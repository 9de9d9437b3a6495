"""What made an artifact: code version, git revision, library versions, host, command line."""

from __future__ import annotations

import functools
import hashlib
import platform
import subprocess
import sys
from datetime import datetime, timezone
from importlib import metadata
from pathlib import Path

import workbench

LIBRARIES = ("numpy", "numba", "polars", "mcap", "torch", "rerun-sdk")


@functools.cache
def git_revision() -> dict[str, object]:
    """The checkout the package runs from (``unknown`` for an installed wheel)."""
    root = Path(workbench.__file__).resolve().parent.parent
    try:
        rev = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True,
                             text=True, timeout=5, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--",
                                "workbench"], capture_output=True, text=True, timeout=5,
                               check=True).stdout.strip() != ""
        return {"revision": rev, "dirty": dirty}
    except (OSError, subprocess.SubprocessError):
        return {"revision": "unknown", "dirty": False}


@functools.cache
def software() -> dict[str, object]:
    versions = {}
    for lib in LIBRARIES:
        try:
            versions[lib] = metadata.version(lib)
        except metadata.PackageNotFoundError:
            versions[lib] = None
    return {"workbench": workbench.__version__, "git": git_revision(),
            "python": platform.python_version(), "libraries": versions}


def stamp() -> dict[str, object]:
    return {"created_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
            "host": platform.node(), "command_line": sys.argv, "software": software()}


def sha256_file(path: Path) -> str:
    """Hex SHA-256 of a file, read in 1 MiB chunks."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()
