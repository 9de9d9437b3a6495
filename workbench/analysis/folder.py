"""The folder of ``evaluate --figures DIR``: what it will hold, refused if any of it exists
(unless --force), and each file written whole (temporary file, then rename)."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from workbench.errors import OutputExistsError

FILES = ("report.md", "evaluation.json",
         *(f"{n}.{e}" for n in ("free_run", "error", "hysteresis", "bode") for e in ("png", "svg")))


def refuse_existing(folder: Path, *, force: bool) -> None:
    """Raise OutputExistsError naming the first file of the report already in ``folder``."""
    if force or not folder.exists():
        return
    taken = [f for f in FILES if (folder / f).exists()]
    if taken:
        raise OutputExistsError(f"{folder / taken[0]} exists; choose another --figures DIR or "
                                "pass --force to replace the report")


def write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}-", dir=path.parent)
    mask = os.umask(0)
    os.umask(mask)
    os.chmod(tmp, 0o666 & ~mask)
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
