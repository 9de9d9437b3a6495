"""One line for an exception the workbench did not raise on purpose.

A user never sees a traceback: an operating-system error names the file and the reason, memory
exhaustion says to ask for less, and anything else is reported as the bug it is, with the
place it happened and how to get the traceback for a report.
"""

from __future__ import annotations

import errno
import traceback
from pathlib import Path

from workbench.errors import EXIT_FAILURE, EXIT_USAGE

PACKAGE = Path(__file__).resolve().parent.parent  # .../workbench
BAD_PATH = (FileNotFoundError, IsADirectoryError, NotADirectoryError)


def describe_unexpected(exc: BaseException, debug_env: str) -> tuple[str, int]:
    """(one-line message, exit code) for an exception outside the `WorkbenchError` tree."""
    if isinstance(exc, MemoryError):
        return ("out of memory: this request needs more than the machine has; ask for less "
                "(a shorter --duration, a lower --rate, a smaller model)"), EXIT_FAILURE
    if isinstance(exc, OSError) and (exc.filename or exc.errno):
        where = f" {exc.filename}" if exc.filename else ""
        reason = exc.strerror or errno.errorcode.get(exc.errno or 0, str(exc))
        code = EXIT_USAGE if isinstance(exc, BAD_PATH) else EXIT_FAILURE
        hint = "check the path" if code == EXIT_USAGE else "check the path, its permissions " \
            "and the free space"
        return f"cannot use{where}: {reason}; {hint}", code
    text = " ".join(str(exc).split()) or "(no message)"
    return (f"unexpected {type(exc).__name__}: {text} (at {_where(exc)}). This is a bug in "
            "the workbench, not in your input: please report it with this line and the "
            f"command to the workbench's issue tracker; {debug_env}=1 (or `workbench "
            "--debug …`) prints the traceback"), EXIT_FAILURE


def _where(exc: BaseException) -> str:
    """The innermost frame inside the workbench package (else the innermost at all)."""
    frames = traceback.extract_tb(exc.__traceback__)
    ours = [f for f in frames if Path(f.filename).resolve().is_relative_to(PACKAGE)]
    frame = (ours or frames or [None])[-1]
    if frame is None:
        return "an unknown place"
    path = Path(frame.filename).resolve()
    shown = path.relative_to(PACKAGE.parent) if path.is_relative_to(PACKAGE.parent) else path
    return f"{shown}:{frame.lineno} in {frame.name}"
