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
from dataclasses import dataclass

import numpy as np

from workbench.loop import Divergence, closed_loop
from workbench.metrics import reference_at_readings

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


def tuning_window(reference: np.ndarray, rate_hz: float, settle_n: int) -> np.ndarray:
    """The part of ``reference`` a tuner's run tracks: the settling phase and at most
    ``TUNE_S`` (never fewer than ``TUNE_MIN_SAMPLES``) of tracking."""
    return reference[:min(reference.size,
                          settle_n + max(TUNE_MIN_SAMPLES, round(TUNE_S * rate_hz)))]


@dataclass(frozen=True)
class IaeRun:
    """What one closed-loop IAE evaluation needs: the twin, the tracked window ``ref``
    (settling included), the reference at the readings' instants ``aimed`` (after the
    settling), ``settle_n``, the seed, the divergence detector and the IAE of holding still."""

    twin: object
    ref: np.ndarray
    aimed: np.ndarray
    settle_n: int
    seed: int | None
    divergence: Divergence
    stalled: float
    score: str = "displacement"  # or "true_displacement": a simulated twin's truth

    @classmethod
    def of(cls, twin, reference: np.ndarray, *, settle_n: int, seed: int | None,
           latency_periods: float = 0.0, score: str = "displacement") -> IaeRun:
        rate = twin.info.rate_hz
        ref = tuning_window(reference, rate, settle_n)
        aimed = reference_at_readings(ref, latency_periods)[settle_n:]
        stalled = float(np.sum(np.abs(ref[settle_n:] - ref[0])) / rate) + 1e-12
        return cls(twin, ref, aimed, settle_n, seed, Divergence.for_reference(ref, rate),
                   stalled, score)

    def cost(self, controller) -> tuple[float, bool]:
        """(IAE of ``controller`` [um·s], completed). A run that the divergence detector
        stopped scores the IAE of a stalled loop, more the earlier it stopped."""
        result = closed_loop(self.twin, controller, self.ref, seed=self.seed,
                             divergence=self.divergence)
        cols, n = result.columns, self.ref.size
        if result.status != "completed":
            return self.stalled * (2.0 + (n - cols["t_ns"].size) / n), False
        if self.score != "displacement" and self.score in cols:  # the stage itself, now
            e = self.ref[self.settle_n:] - cols[self.score][1 + self.settle_n:]
        else:  # the readings, against r at the instants they measured
            e = self.aimed - cols["displacement"][1 + self.settle_n:]
        return float(np.sum(np.abs(e)) / self.twin.info.rate_hz), True


def tune_iae(twin, reference: np.ndarray, build: Callable[[np.ndarray], object],
             x0: np.ndarray, *, seed: int | None, settle_n: int = 0, max_evals: int = 120,
             step: float = 0.7, backtrack: int = 0, latency_periods: float = 0.0,
             score: str = "displacement", progress: Callable[[int, float], None] | None = None
             ) -> tuple[np.ndarray | None, float, int, float]:
    """Nelder–Mead over log10-parameters ``x`` minimising the closed-loop IAE of
    ``build(10**x)`` on ``twin`` tracking ``reference``; returns (best 10**x or None, its IAE,
    evaluations, the IAE of holding still). The first ``settle_n`` reference samples are the
    settling phase, not scored; the readings are scored against the reference at the instants
    they measured (``latency_periods`` late). With ``backtrack`` = n, a start that tracks worse
    than holding still is scaled down a decade at a time, up to n times, before the search:
    from an unstable start every simplex vertex may be unstable too, and the "best" would be
    the mildest limit cycle. ``score`` is the column the IAE is taken on
    (``true_displacement``: a simulated twin's truth, where it has one; the readings
    otherwise)."""
    run = IaeRun.of(twin, reference, settle_n=settle_n, seed=seed,
                    latency_periods=latency_periods, score=score)
    evals = 0
    best: tuple[float, np.ndarray | None] = (math.inf, None)

    def iae(x: np.ndarray) -> float:
        nonlocal evals, best
        evals += 1
        params = 10.0 ** np.clip(x, -12, 12)
        cost, done = run.cost(build(params))
        if done and cost < best[0]:
            best = (cost, params)
        if progress is not None:
            progress(evals, best[0])
        return cost

    from scipy.optimize import minimize  # 0.3 s to import: only a tuned run pays it

    x0 = np.asarray(x0, dtype=np.float64)
    for _ in range(backtrack):
        if iae(x0) < run.stalled:
            break
        x0 = x0 - 1.0
    minimize(iae, x0, method="Nelder-Mead",
             options={"maxfev": max_evals, "xatol": 0.01, "fatol": 1e-9, "initial_simplex":
                      x0 + np.vstack([np.zeros(x0.size), step * np.eye(x0.size)])})
    return best[1], best[0], evals, run.stalled
