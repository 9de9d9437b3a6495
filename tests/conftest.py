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


@pytest.fixture
def cli():
    return run_cli
