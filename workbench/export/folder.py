"""Writing an export: into a temporary sibling of the output, moved into place only once it
is complete and verified, so that a failure, a refused verification or Ctrl-C leaves no half
folder, and an existing output is replaced only with ``--force``."""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from pathlib import Path

from workbench.errors import OutputExistsError
from workbench.logs.output import ensure_parent


def check_output(out: Path, *, force: bool) -> Path:
    """Refuse before any work: an existing output without --force, an unwritable parent."""
    out = Path(out)
    if out.exists() and not force:
        raise OutputExistsError(f"{out} exists; choose another --out or pass --force to "
                                "replace it")
    ensure_parent(out)
    return out


@contextlib.contextmanager
def staged(out: Path, *, force: bool):
    """Yield a temporary folder; on success it becomes ``out`` (a folder), or its one file
    named like ``out`` becomes ``out`` (a file target)."""
    out = check_output(out, force=force)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}-", dir=out.parent))
    try:
        yield tmp
        single = tmp / out.name
        made = single if single.is_file() and len(list(tmp.iterdir())) == 1 else tmp
        old = None
        if out.exists() or out.is_symlink():
            old = out.with_name(f".{out.name}-replaced-{os.getpid()}")
            os.rename(out, old)
        os.rename(made, out)
        if old is not None:
            shutil.rmtree(old) if old.is_dir() else old.unlink()
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def write_files(root: Path, files: dict[str, str]) -> None:
    for name, text in files.items():
        path = root / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
