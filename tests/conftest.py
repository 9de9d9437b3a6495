import contextlib
import functools
import hashlib
import io
import json
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

# One BLAS/OpenMP thread per process, set before numpy loads (here, in every xdist worker and in
# every `workbench` process a test starts): the suite runs two workers on two cores, so a
# second thread only competes for a core. OpenBLAS's idle threads spin: a NARMAX training on
# p753 (6 s record, 12 LM iterations a stage) cost 61.4 s of CPU with two threads, 12.6 s with
# one, the same model to the last digit of every trial run on it (2026-12-16, this VM). A
# caller's own setting wins.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")


def doc_blocks(name: str, lang: str = "python") -> list[str]:
    """The fenced code blocks of ``docs/NAME`` in ``lang``."""
    text = (ROOT / "docs" / name).read_text()
    return re.findall(rf"```{lang}\n(.*?)```", text, flags=re.S)


def workbench_cmd(*args: str) -> list[str]:
    return [sys.executable, "-m", "workbench", *map(str, args)]


# A file to append one line per `run_cli` process to (the calling test, the verb, the child's
# CPU seconds): how the suite's remaining process starts are counted (issue 23).
CLI_LOG_ENV = "WORKBENCH_TEST_CLI_LOG"


def run_cli(*args, cwd=None, check=True, timeout=120) -> subprocess.CompletedProcess:
    """``python -m workbench ARGS`` in a process of its own (signals, crashes, import
    isolation, a current directory); `run_main` where a test needs none of these."""
    import resource  # POSIX, as are the suite's ptys and signals

    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    proc = subprocess.run(workbench_cmd(*args), cwd=cwd, capture_output=True, text=True,
                          timeout=timeout, env={**os.environ, "PYTHONPATH": str(ROOT)})
    if os.environ.get(CLI_LOG_ENV):
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu_s = after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime
        test = os.environ.get("PYTEST_CURRENT_TEST", "?").split(" ")[0]
        with open(os.environ[CLI_LOG_ENV], "a") as log:
            log.write(f"{test}\t{' '.join(map(str, args[:2]))}\t{cpu_s:.2f}\n")
    if check and proc.returncode != 0:
        raise AssertionError(f"workbench {' '.join(map(str, args))} failed "
                             f"({proc.returncode}):\n{proc.stdout}\n{proc.stderr}")
    return proc


def run_main(*args, cwd=None, check=True, timeout=None) -> subprocess.CompletedProcess:
    """`run_cli` in this process (``workbench.cli.main``): the same exit code, stdout and
    stderr without a new interpreter's imports and numba's cache loads — for tests that need
    no process of their own (no signals, no crash, no import isolation, no plugin module found
    on the current directory). ``cwd`` is the current directory during the call; ``timeout``
    is accepted for a drop-in swap and ignored (pytest-timeout still stops a hang)."""
    from workbench.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.chdir(cwd or os.getcwd()), contextlib.redirect_stdout(out), \
            contextlib.redirect_stderr(err):
        code = main([str(a) for a in args])
    proc = subprocess.CompletedProcess(list(args), code, out.getvalue(), err.getvalue())
    if check and code != 0:
        raise AssertionError(f"workbench {' '.join(map(str, args))} failed ({code}):\n"
                             f"{proc.stdout}\n{proc.stderr}")
    return proc


@pytest.fixture
def cli():
    return run_main


@functools.lru_cache(maxsize=1)
def source_hash() -> str:
    """SHA-256 of every file of the package (its Python and the C it exports): a change to
    the training code, a preset or a kernel makes `shared_workspace` build afresh."""
    digest = hashlib.sha256()
    for path in sorted((ROOT / "workbench").rglob("*")):
        if path.is_file() and "__pycache__" not in path.parts:
            digest.update(str(path.relative_to(ROOT)).encode() + b"\0" + path.read_bytes())
    return digest.hexdigest()


def _cache_root(tmp_path_factory) -> Path:
    """A folder of this test session shared by its xdist workers (each worker's basetemp is
    ``pytest-N/popen-gwK``); without xdist, the session's own basetemp."""
    base = tmp_path_factory.getbasetemp()
    root = (base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base) / "shared-workspaces"
    root.mkdir(exist_ok=True)
    return root


def shared_workspace(tmp_path_factory, name: str, steps) -> Path:
    """A workspace made by the `workbench` command lines ``steps`` (each without
    ``--workspace``), built once per test session and copied for each caller.

    For files that need the same record and trained model only to have *a* trained model (a
    controller's, a replay's, one to judge): each file after the first saves the training.
    The build is keyed by ``steps`` and `source_hash` and runs under an exclusive
    `fcntl.flock`, so the xdist worker that comes second waits for the first one's build
    instead of repeating it; a build that fails is never used (the next caller builds again,
    and fails the same way, in its own test). Each caller gets a fresh copy under
    ``tmp_path_factory.mktemp(name)``: its writes never reach another file.
    """
    import fcntl  # POSIX, as are the suite's ptys and signals

    steps = [[str(a) for a in argv] for argv in steps]
    key = hashlib.sha256(json.dumps([source_hash(), steps]).encode()).hexdigest()[:20]
    root = _cache_root(tmp_path_factory)
    built = root / key
    with open(root / f"{key}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # released when the file closes
        if not (built / ".complete").exists():
            partial = root / f"{key}.partial"
            shutil.rmtree(partial, ignore_errors=True)
            partial.mkdir()
            for argv in steps:
                run_main(*argv, "--workspace", partial)
            (partial / ".complete").write_text(json.dumps(steps, indent=1))
            shutil.rmtree(built, ignore_errors=True)  # a copy interrupted mid-way, if any
            partial.rename(built)
    dest = tmp_path_factory.mktemp(name)
    shutil.copytree(built, dest, dirs_exist_ok=True,
                    ignore=shutil.ignore_patterns(".complete"))
    return dest


# `--dist loadfile` hands each worker one file at a time, in the order of this list first (the
# costliest first, so that the last file a worker takes is a short one), then the rest as
# collected. xdist's own order (most tests first) put the recipes and the trained-model files
# last: one worker ran the tail alone. CPU seconds per file inside a whole-suite run (its worker's
# and its subprocesses', `WORKBENCH_TEST_CPU_LOG`), 2-core VM, 2026-12-16; wall-bound files
# (real-time links, a browser) are placed by their wall time. Re-measure when a file grows
# (test_suite_order.py checks only that every name here is a file).
COSTLIEST_FIRST = (
    "test_control.py",                 # 52 s (builds the shared p753 NARMAX: 34 s of wall)
    "test_iftsmc.py",                  # 45 s (a GRU trained)
    "test_recipe_rig_emulated.py",     # 15 s, 41 s of wall: its device stages in real time
    "test_export.py",                  # 35 s (C compiled and run)
    "test_families.py",                # 34 s
    "test_notebooks.py",               # 23 s
    "test_web_viewer.py",              # 11 s, 27 s of wall: a browser renders
    "test_recipe_cheng2016_nmpc.py",   # 18 s
    "test_foreign_stages.py",          # 17 s
    "test_executor.py",                # 12 s, 20 s of wall: a local Ray
    "test_cli_acquire.py",             # 15 s, more wall: real-time acquisitions
    "test_bad_input.py",               # 15 s
    "test_rig.py",                     # 14 s
    "test_recipe_gru_iftsmc.py",       # 14 s
    "test_boucwen.py",                 # 12 s
    "test_recipe_quickstart.py",       # 11 s
    "test_logs_crash.py",              # 11 s
    "test_identification.py",          # 11 s (after test_control built the shared model)
    # 10 s down to 5 s
    "test_bad_input_parsers.py", "test_architecture.py", "test_headlines.py",
    "test_pipeline.py", "test_ss.py", "test_datasets.py", "test_recipe_delay_ekf.py",
    "test_analysis.py",
)

def pytest_configure(config):
    _file_cpu["on"] = _measuring(config)
    if getattr(config.option, "loadscopereorder", False):
        config.option.loadscopereorder = False  # keep the order set below
    _warm_kernels(config)


def _warm_kernels(config) -> None:
    """With two or more xdist workers, compile the costliest numba kernels once before they
    start, one group per core (`tests/warm_kernels.py`): on a clean clone both workers compiled
    the same kernels at once. ≈ 2 s when numba's cache is warm; WORKBENCH_WARM_KERNELS=0 skips
    it. A group that fails is reported and the suite goes on (its tests compile for themselves)."""
    workers = getattr(config.option, "numprocesses", None)
    if (hasattr(config, "workerinput") or not isinstance(workers, int) or workers < 2
            or os.environ.get("WORKBENCH_WARM_KERNELS", "1") == "0"):
        return
    start = time.monotonic()
    script = Path(__file__).with_name("warm_kernels.py")
    groups = {g: subprocess.Popen([sys.executable, str(script), g], stdout=subprocess.DEVNULL,
                                  stderr=subprocess.PIPE, text=True)
              for g in ("control", "models")}
    failed = []
    for name, proc in groups.items():
        try:
            _, err = proc.communicate(timeout=900)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.communicate()
            failed.append(f"{name}: still compiling after 900 s, stopped")
            continue
        if proc.returncode:
            failed.append(f"{name}: {(err.strip().splitlines() or ['?'])[-1]}")
    sys.stderr.write(f"numba kernels warmed in {time.monotonic() - start:.0f} s"
                     + (f" (failed: {'; '.join(failed)})" if failed else "") + "\n")


def pytest_collection_modifyitems(session, config, items):
    rank = {name: i for i, name in enumerate(COSTLIEST_FIRST)}
    first = len(rank)
    order = {}
    for i, item in enumerate(items):  # files stay together, tests within a file keep their order
        order.setdefault(item.path.name, (rank.get(item.path.name, first), i))
    items.sort(key=lambda item: order[item.path.name])


# p753 at 10 kHz identified from a 6 s 1–200 Hz multisine (seed 11) with the default NARMAX
# training: `test_control.py` closes its loops on it (NMPC, replay, the model twin) and
# `test_identification.py` judges it against ARX. Built once a session (`shared_workspace`):
# 36 s of CPU with one BLAS thread (121 s with two, as measured for issue 23).
P753_NARMAX = (
    ("acquire", "--plant", "p753", "--excitation", "multisine", "--band", "1:200",
     "--duration", "6", "--rate", "10000", "--seed", "11", "--out", "runs/id.mcap"),
    ("datasets", "create", "id", "--from", "runs/id.mcap"),
    ("train", "narmax", "--dataset", "id", "--out", "models/m"),
)


# A file to append each test file's CPU and wall seconds to, as its worker measured them (its own
# and its reaped children's CPU, setup and teardown included): how COSTLIEST_FIRST is measured. Off unless
# set: `WORKBENCH_TEST_CPU_LOG=/tmp/cpu.tsv pytest -n 2 --dist loadfile`.
CPU_LOG_ENV = "WORKBENCH_TEST_CPU_LOG"
_file_cpu = {"name": None, "start_s": 0.0, "wall_s": 0.0}


def _cpu_s() -> float:
    import resource

    me, children = (resource.getrusage(w) for w in (resource.RUSAGE_SELF,
                                                     resource.RUSAGE_CHILDREN))
    return me.ru_utime + me.ru_stime + children.ru_utime + children.ru_stime


def _log_file_cpu(next_name) -> None:
    if _file_cpu["name"] is not None:
        with open(os.environ[CPU_LOG_ENV], "a") as log:
            log.write(f"{_file_cpu['name']}\t{_cpu_s() - _file_cpu['start_s']:.1f}\t"
                      f"{time.perf_counter() - _file_cpu['wall_s']:.1f}\t"
                      f"{os.environ.get('PYTEST_XDIST_WORKER', 'main')}\n")
    _file_cpu.update(name=next_name, start_s=_cpu_s(), wall_s=time.perf_counter())


def _measuring(config) -> bool:
    """Logging, and not the xdist controller (its workers measure; it only relays)."""
    worker = hasattr(config, "workerinput")
    return bool(os.environ.get(CPU_LOG_ENV)) and (worker or not config.option.numprocesses)


def pytest_runtest_logstart(nodeid, location):
    name = nodeid.split("::")[0].rpartition("/")[2]
    if _file_cpu.get("on") and name != _file_cpu["name"]:
        _log_file_cpu(name)


def pytest_sessionfinish(session, exitstatus):
    if _file_cpu.get("on"):
        _log_file_cpu(None)
