"""Dataset build throughput, regressor construction vs a per-sample loop, and build memory
with many logs vs one.

Budgets: build >= 2 M samples/s; regressors >= 10 M rows/s; peak RSS follows the largest log.
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from workbench.datasets import BuildConfig, DatasetVersion, create, narx
from workbench.logs import SessionWriter
from workbench.signals import COMMAND, DISPLACEMENT, T_NS, TRUE_DISPLACEMENT
from workbench.workspace import Workspace

CHANNELS = (T_NS, COMMAND, DISPLACEMENT, TRUE_DISPLACEMENT)


def _log(path: Path, n: int, seed: int = 0) -> None:
    rng = np.random.default_rng(seed)
    with SessionWriter(path, session={"kind": "bench", "rate_hz": 1e4},
                       streams={"/samples": CHANNELS}, force=True) as w:
        for s in range(0, n, 100_000):
            m = min(100_000, n - s)
            w.write("/samples", {"t_ns": (s + 1 + np.arange(m, dtype=np.int64)) * 100_000,
                                 "command": rng.normal(size=m), "displacement": rng.normal(size=m),
                                 "true_displacement": rng.normal(size=m)})


def build_speed() -> list[dict]:
    with tempfile.TemporaryDirectory() as tmp:
        ws = Workspace.resolve(tmp)
        ws.runs.mkdir()
        n = 4_000_000
        _log(ws.runs / "big.mcap", n)
        t0 = time.perf_counter()
        create(BuildConfig(name="b", sources=("runs/big.mcap",)), ws)
        build = n / (time.perf_counter() - t0)
        train = DatasetVersion.open("b", ws).split("train")
        t0 = time.perf_counter()
        X, y = narx(train, na=3, nb=2)
        fast = X.shape[0] / (time.perf_counter() - t0)
        seg = next(train.segments())
        u, yy = seg["command"][:200_000].tolist(), seg["displacement"][:200_000].tolist()
        t0 = time.perf_counter()
        rows = [[yy[k - 1], yy[k - 2], yy[k - 3], u[k], u[k - 1], u[k - 2]]
                for k in range(3, len(u))]
        np.asarray(rows)
        slow = len(rows) / (time.perf_counter() - t0)
    return [
        {"name": "dataset build from a session log", "value": build / 1e6, "unit": "M samples/s",
         "budget": ">= 2", "ok": build >= 2e6, "baseline": "—", "ratio": 1.0},
        {"name": "NARMAX regressors (na=3, nb=2)", "value": fast / 1e6, "unit": "M rows/s",
         "budget": ">= 10", "ok": fast >= 10e6, "baseline": f"per-sample loop {slow / 1e6:.2f} M/s",
         "ratio": fast / slow},
    ]


PROBE = """
import resource, sys
from workbench.datasets import BuildConfig, create
from workbench.workspace import Workspace
ws = Workspace.resolve(sys.argv[1])
create(BuildConfig(name=sys.argv[2], sources=tuple(sys.argv[3:])), ws)
print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
"""


def _rss(root: Path, name: str, sources: list[str]) -> float:
    out = subprocess.run([sys.executable, "-c", PROBE, str(root), name, *sources],
                         capture_output=True, text=True, check=True).stdout
    return int(out.strip().splitlines()[-1]) / 1024


def build_memory() -> list[dict]:
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        (root / "runs").mkdir()
        for i in range(8):
            _log(root / "runs" / f"{i}.mcap", 1_000_000, seed=i)
        one = _rss(root, "one", ["runs/0.mcap"])
        eight = _rss(root, "eight", [f"runs/{i}.mcap" for i in range(8)])
    return [{"name": "dataset build peak RSS, 8 logs", "value": eight, "unit": "MB",
             "budget": "~ 1 log", "ok": eight < 1.3 * one, "baseline": f"1 log: {one:.0f} MB",
             "ratio": eight / one}]


BENCHMARKS = (build_speed, build_memory)
