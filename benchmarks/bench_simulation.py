"""Batch simulation of p753 on a 20 kHz grid, and step() overhead per control period.

Baselines in the same process: scipy's solve_ivp on the same equations (batch), and a
plain-Python step of the same equations (step). Budgets: >= 2 M samples/s, <= 10 us/step.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

sys.path.insert(0, str(Path(__file__).parent))
from baselines import ReferencePEA, ode_rhs  # noqa: E402

from workbench.composition import make_plant  # noqa: E402
from workbench.plants.presets import P753  # noqa: E402

GRID = {"sim_rate_hz": 20_000.0}


def best_of(fn, repeat=3) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def batch() -> dict:
    rate = 20_000.0  # one fine step per sample: samples/s = internal steps/s
    plant = make_plant("p753", args=GRID, rate_hz=rate)
    n = 2_000_000
    u = 50 + 60 * np.sin(2 * np.pi * 37 * np.arange(n) / rate)
    plant.simulate(u[:1000])  # compile / load the kernel
    fast = n / best_of(lambda: plant.simulate(u))
    m = 400  # solve_ivp is slow: a short segment
    rhs, size = ode_rhs(P753, lambda t: u[min(int(t * rate), m - 1)])
    t_ivp = best_of(lambda: solve_ivp(rhs, (0, m / rate), np.zeros(size),
                                      t_eval=np.arange(1, m + 1) / rate, max_step=1 / rate,
                                      rtol=1e-6, atol=1e-9), repeat=1)
    slow = m / t_ivp
    return {"name": "simulate p753 @ 20 kHz grid", "value": fast / 1e6, "unit": "M samples/s",
            "budget": ">= 2", "ok": fast >= 2e6, "baseline": f"solve_ivp {slow / 1e3:.1f} k/s",
            "ratio": fast / slow}


def step() -> dict:
    plant = make_plant("p753")  # 10 kHz control, 4 substeps
    n = 50_000
    u = (50 + 60 * np.sin(np.arange(n) * 1e-3)).tolist()
    for c in u[:100]:
        plant.step(c)

    def run_steps():
        for c in u:
            plant.step(c)

    per_step = best_of(run_steps) / n
    plant.reset(0)
    ref = ReferencePEA(plant._P, plant._S)
    per_ref = best_of(lambda: [ref.step(c) for c in u[:5000]]) / 5000
    batch_per = best_of(lambda: plant.simulate(np.asarray(u))) / n
    return {"name": "step() p753 @ 10 kHz (4 substeps)", "value": per_step * 1e6, "unit": "us/step",
            "budget": "<= 10", "ok": per_step <= 10e-6,
            "baseline": f"plain-Python step {per_ref * 1e6:.1f} us; batch {batch_per * 1e6:.2f} us/sample",
            "ratio": per_ref / per_step}


BENCHMARKS = (batch, step)
