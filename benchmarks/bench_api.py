"""``import workbench``: the public API's names resolve lazily, so importing the package costs
only its ``__init__`` (budget ≤ 0.3 s, measured inside a fresh process around the import
alone), against the same process importing eagerly what the API functions and the estimators
need (acquisition, training with torch, the estimators with scikit-learn)."""

from __future__ import annotations

import subprocess
import sys

PROBE = """
import time
t0 = time.perf_counter()
import workbench
{eager}
print(time.perf_counter() - t0)
"""
EAGER = "import workbench.acquisition, workbench.trials, workbench.training.run, " \
        "workbench.estimators"


def _seconds(eager: str) -> float:
    out = subprocess.run([sys.executable, "-c", PROBE.format(eager=eager)], capture_output=True,
                         text=True, check=True)
    return float(out.stdout.strip())


def import_workbench() -> dict:
    _seconds("")  # bytecode cached once, as after any install
    lazy = min(_seconds("") for _ in range(5))
    eager = min(_seconds(EAGER) for _ in range(2))
    return {"name": "import workbench", "value": lazy, "unit": "s", "budget": "<= 0.3 s",
            "ok": lazy <= 0.3, "ratio": eager / lazy,
            "baseline": f"importing what the API uses eagerly {eager:.2f} s"}


BENCHMARKS = [import_workbench]
