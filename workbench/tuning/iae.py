"""Tuning by the integral of the absolute error in closed loop, the way `003_…` tuned its PI.

`tune_iae` runs the closed loop (`workbench.loop.closed_loop`, the very loop of a trial) on a
twin of the plant — a simulator with another noise seed, or an identified model — over the
reference to be tracked, and minimises IAE = Σ|e|Δt over log-parameters with Nelder–Mead. An
unstable candidate ends early through the divergence detector and scores the IAE of a stalled
loop, so the search stays in the stable region. `static_gain` measures the µm-per-V a start
is scaled by.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from workbench.loop import Divergence, closed_loop

TUNE_S = 0.3  # tracking time per evaluation (at most; the reference's own length if shorter)
TUNE_MIN_SAMPLES = 1000  # … but never fewer samples: at 1 kHz, 0.3 s is a third of a 1 Hz sine


def static_gain(plant, seed: int | None, ramp_s: float = 0.05) -> float:
    """µm per V from a slow ramp over the middle of the command range (hysteresis averaged)."""
    info = plant.info
    rest = plant.reset(seed)
    lo, hi = info.command_min_v, info.command_max_v
    mid, half = (lo + hi) / 2, (hi - lo) / 4
    n = max(10, round(ramp_s * info.rate_hz))
    up = rest.command_v + (mid + half - rest.command_v) * np.linspace(0, 1, n)
    block = plant.simulate(up)
    y = block["displacement"]
    du = float(up[-1] - up[n // 2])
    g = float(y[-1] - y[n // 2]) / du if du else 0.0
    return g if math.isfinite(g) and abs(g) > 1e-12 else 1.0


def tune_iae(twin, reference: np.ndarray, build: Callable[[np.ndarray], object],
             x0: np.ndarray, *, seed: int | None, settle_n: int = 0, max_evals: int = 120,
             step: float = 0.7, backtrack: int = 0, score: str = "displacement",
             progress: Callable[[int, float], None] | None = None
             ) -> tuple[np.ndarray | None, float, int, float]:
    """Nelder–Mead over log10-parameters ``x`` minimising the closed-loop IAE of
    ``build(10**x)`` on ``twin`` tracking ``reference``; returns (best 10**x or None, its IAE,
    evaluations, the IAE of holding still). The first ``settle_n`` reference samples are the
    settling phase, not scored. With ``backtrack`` = n, a start that tracks worse than holding
    still is scaled down a decade at a time, up to n times, before the search: from an
    unstable start every simplex vertex may be unstable too, and the "best" would be the
    mildest limit cycle. ``score`` is the column the IAE is taken on (``true_displacement``:
    a simulated twin's truth, where it has one; the measured displacement otherwise)."""
    info = twin.info
    n_tune = min(reference.size,
                 settle_n + max(TUNE_MIN_SAMPLES, round(TUNE_S * info.rate_hz)))
    ref = reference[:n_tune]
    divergence = Divergence.for_reference(ref, info.rate_hz)
    stalled = float(np.sum(np.abs(ref[settle_n:] - ref[0])) / info.rate_hz) + 1e-12
    evals = 0
    best: tuple[float, np.ndarray | None] = (math.inf, None)

    def iae(x: np.ndarray) -> float:
        nonlocal evals, best
        evals += 1
        params = 10.0 ** np.clip(x, -12, 12)
        result = closed_loop(twin, build(params), ref, seed=seed, divergence=divergence)
        cols = result.columns
        if result.status != "completed":
            return stalled * (2.0 + (n_tune - cols["t_ns"].size) / n_tune)
        e = ref[settle_n:] - cols[score if score in cols else "displacement"][1 + settle_n:]
        cost = float(np.sum(np.abs(e)) / info.rate_hz)
        if cost < best[0]:
            best = (cost, params)
        if progress is not None:
            progress(evals, best[0])
        return cost

    from scipy.optimize import minimize  # 0.3 s to import: only a tuned run pays it

    x0 = np.asarray(x0, dtype=np.float64)
    for _ in range(backtrack):
        if iae(x0) < stalled:
            break
        x0 = x0 - 1.0
    minimize(iae, x0, method="Nelder-Mead",
             options={"maxfev": max_evals, "xatol": 0.01, "fatol": 1e-9, "initial_simplex":
                      x0 + np.vstack([np.zeros(x0.size), step * np.eye(x0.size)])})
    return best[1], best[0], evals, stalled
