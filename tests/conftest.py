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


# `--dist loadfile` hands each worker one file at a time, in the order of this list first (the
# costliest first, so that the last file a worker takes is a short one), then the rest as
# collected. xdist's own order (most tests first) put the recipes and the trained-model files
# last: one worker ran the tail alone. CPU seconds per file (a worker's and its subprocesses'),
# measured on the 2-core VM for issue 23; re-measure when a file grows (test_suite_order.py
# checks only that every name here is a file).
COSTLIEST_FIRST = (
    "test_control.py",                 # 227 s (the trained NARMAX and its trials)
    "test_identification.py",          # 110 s
    "test_iftsmc.py",                  # 84 s (a GRU trained)
    "test_families.py",                # 62 s
    "test_recipe_cheng2016_nmpc.py",   # 58 s
    "test_cli_acquire.py",             # 44 s, its wall more: real-time acquisitions
    "test_recipe_rig_emulated.py",     # 40 s (its device stages run twice)
    "test_recipe_quickstart.py",       # 36 s
    "test_notebooks.py",               # ~32 s (its docstring's figure; new from main)
    "test_recipe_gru_iftsmc.py",       # 28 s
    # 25 s down to 15 s
    "test_viz.py", "test_recipe_delay_ekf.py", "test_ss.py", "test_rig.py",
    "test_foreign_stages.py", "test_analysis.py", "test_recipe_stick_slip.py", "test_export.py",
    "test_datasets.py", "test_bad_input.py", "test_passd.py", "test_web_viewer.py",
)


def pytest_configure(config):
    if getattr(config.option, "loadscopereorder", False):
        config.option.loadscopereorder = False  # keep the order set below


def pytest_collection_modifyitems(session, config, items):
    rank = {name: i for i, name in enumerate(COSTLIEST_FIRST)}
    first = len(rank)
    order = {}
    for i, item in enumerate(items):  # files stay together, tests within a file keep their order
        order.setdefault(item.path.name, (rank.get(item.path.name, first), i))
    items.sort(key=lambda item: order[item.path.name])
