import contextlib
import io
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def doc_blocks(name: str, lang: str = "python") -> list[str]:
    """The fenced code blocks of ``docs/NAME`` in ``lang``."""
    text = (ROOT / "docs" / name).read_text()
    return re.findall(rf"```{lang}\n(.*?)```", text, flags=re.S)


def workbench_cmd(*args: str) -> list[str]:
    return [sys.executable, "-m", "workbench", *map(str, args)]


def run_cli(*args, cwd=None, check=True, timeout=120) -> subprocess.CompletedProcess:
    proc = subprocess.run(workbench_cmd(*args), cwd=cwd, capture_output=True, text=True,
                          timeout=timeout, env={**os.environ, "PYTHONPATH": str(ROOT)})
    if check and proc.returncode != 0:
        raise AssertionError(f"workbench {' '.join(map(str, args))} failed "
                             f"({proc.returncode}):\n{proc.stdout}\n{proc.stderr}")
    return proc


def run_main(*args, check=True, timeout=None) -> subprocess.CompletedProcess:
    """`run_cli` in this process (``workbench.cli.main``): the same exit code, stdout and
    stderr without a new interpreter's imports and numba's cache loads — for tests that need
    no process of their own (no signals, no crash, no import isolation). ``timeout`` is
    accepted for a drop-in swap and ignored."""
    from workbench.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main([str(a) for a in args])
    proc = subprocess.CompletedProcess(list(args), code, out.getvalue(), err.getvalue())
    if check and code != 0:
        raise AssertionError(f"workbench {' '.join(map(str, args))} failed ({code}):\n"
                             f"{proc.stdout}\n{proc.stderr}")
    return proc


@pytest.fixture
def cli():
    return run_cli
