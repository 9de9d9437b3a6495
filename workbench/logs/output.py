"""Outputs that appear whole or not at all: written beside the target, moved into place on
success, never replacing an existing file without ``--force``.

A session log is written to ``NAME.partial.mcap`` beside ``NAME.mcap`` from its first byte, so
a session killed at any instant leaves a file whose name says what it is; only a session that
succeeds is moved onto ``NAME.mcap`` (an atomic rename on the same file system), so a failing
``--force`` run leaves the previous log byte for byte.
"""

from __future__ import annotations

import os
from pathlib import Path

from workbench.errors import OutputExistsError, OutputPathError


def partial_path(target: str | os.PathLike) -> Path:
    """Where an unfinished ``target`` lives: ``runs/x.mcap`` -> ``runs/x.partial.mcap``."""
    target = Path(target)
    return target.with_name(f"{target.stem}.partial{target.suffix}")


def ensure_parent(out: Path) -> None:
    """Create ``out``'s folder, refusing (`OutputPathError`) one that cannot be made or
    written into — before any work, for every kind of output."""
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputPathError(f"cannot create the directory {out.parent}: {exc.strerror}") from exc
    if not os.access(out.parent, os.W_OK):
        raise OutputPathError(f"cannot write into {out.parent}: permission denied; choose another "
                              "--out")


def prepare_output(path: str | os.PathLike, *, force: bool) -> Path:
    """Check an output path before any work starts: refuse to overwrite (the target, or the
    partial log of an earlier unfinished session), create parents."""
    out = Path(path)
    if out.is_dir():
        raise OutputPathError(f"{out} is a directory; give a file name such as {out / 'run.mcap'}")
    if out.exists() and not force:
        raise OutputExistsError(f"{out} exists; choose another --out or pass --force to replace it")
    partial = partial_path(out)
    if partial.exists() and not force:
        raise OutputExistsError(f"{partial} exists: the log of an earlier session to {out} that "
                                "did not finish; move it away, or pass --force to replace it")
    ensure_parent(out)
    return out


def existing_log(path: str | os.PathLike) -> tuple[Path, str | None]:
    """The log to inspect for ``path``: itself, or — when only that exists — the partial log a
    session to it left (interrupted, failed or killed), with a note saying which was read."""
    path = Path(path)
    partial = partial_path(path)
    if path.exists():
        later = f"; {partial} holds a later session that did not finish" \
            if partial.exists() and partial != path else ""
        return path, (f"reading {path}{later}" if later else None)
    if partial.exists():
        return partial, (f"{path} does not exist; reading {partial}, the log of a session to it "
                         "that did not finish")
    return path, None


def open_new(path: Path, *, force: bool):
    """Open ``path`` for writing; without ``force`` it must not exist (O_EXCL: two sessions
    writing the same output cannot both start)."""
    flags = os.O_WRONLY | os.O_CREAT | (os.O_TRUNC if force else os.O_EXCL)
    try:
        fd = os.open(path, flags, 0o644)
    except FileExistsError:
        raise OutputExistsError(f"{path} exists (another session writing it?); pass --force to "
                                "replace it") from None
    except OSError as exc:
        raise OutputPathError(f"cannot open {path} for writing: {exc.strerror}") from exc
    return os.fdopen(fd, "wb")


def publish(written: Path, target: Path, *, force: bool) -> None:
    """Move the finished file ``written`` onto ``target`` atomically, and make it durable.

    Without ``force`` a ``target`` that appeared meanwhile is not replaced (a hard link fails
    where the name exists); ``written`` then stays where it is and the error says so."""
    try:
        if force:
            os.replace(written, target)
        else:
            _link_or_rename(written, target)
    except FileExistsError:
        raise OutputExistsError(f"{target} appeared while the session ran; the log is kept as "
                                f"{written}") from None
    except OSError as exc:
        raise OutputPathError(f"cannot move {written} to {target}: {exc.strerror}; the log is "
                              f"kept as {written}") from exc
    _sync_dir(target.parent)


def _link_or_rename(written: Path, target: Path) -> None:
    try:
        os.link(written, target)
    except FileExistsError:
        raise
    except OSError:  # a file system without hard links: check, then rename
        if target.exists():
            raise FileExistsError(target) from None
        os.replace(written, target)
        return
    os.unlink(written)


def _sync_dir(directory: Path) -> None:
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass  # some file systems cannot sync a directory; the rename itself is atomic
    finally:
        os.close(fd)


WRITEBACK_BYTES = 4 << 20  # start the disk writing every 4 MB handed to the OS


class EarlyWriteback:
    """Start the disk writing each closed range of a file at once (Linux ``sync_file_range``,
    which does not wait), so the ``fsync`` that finishes a session waits for the last few MB
    rather than for everything the page cache held back — 30 % of it on this VM's disk. A no-op
    where the call does not exist; durability still rests on that final ``fsync``."""

    _call = None

    def __init__(self, fileobj):
        self._fd = fileobj.fileno()
        self._done = 0
        if EarlyWriteback._call is None:
            EarlyWriteback._call = _sync_file_range() or False

    def handed(self, position: int) -> None:
        """Everything before byte ``position`` was handed to the OS."""
        if self._call and position - self._done >= WRITEBACK_BYTES:
            self._call(self._fd, self._done, position - self._done, _SYNC_FILE_RANGE_WRITE)
            self._done = position


_SYNC_FILE_RANGE_WRITE = 2


def _sync_file_range():
    import ctypes

    try:  # the symbols already loaded into the process, libc's among them
        call = ctypes.CDLL(None, use_errno=True).sync_file_range
    except (OSError, AttributeError, TypeError):  # not Linux (TypeError: Windows' CDLL(None))
        return None
    call.argtypes = [ctypes.c_int, ctypes.c_int64, ctypes.c_int64, ctypes.c_uint]
    call.restype = ctypes.c_int
    return call
