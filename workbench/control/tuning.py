"""Automatic PID tuning by minimising the IAE in closed loop, the way `003_…` tuned its PI.

The tuner runs the closed loop (`workbench.trials.closed_loop`, the very loop of a trial) on
a twin of the plant — a simulator with another noise seed, or an identified model — over the
reference to be tracked, and minimises IAE = Σ|e|Δt over log-gains with Nelder–Mead from
a start derived from the plant's static gain (a slow integral loop). An unstable candidate
ends early through the divergence detector and scores the IAE of a stalled loop, so the
search stays in the stable region; a start that does not track (a payload's low resonance
can make even the slow integral loop limit-cycle) is first scaled down a decade at a time.
Every table's PID baseline is tuned this way, per reference, so the comparison is against a
well-tuned PID rather than a strawman.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from workbench.control.base import Limits
from workbench.control.pid import PidConfig, PidController

TUNE_S = 0.3  # tracking time per evaluation (at most; the reference's own length if shorter)
TRACKS_FRACTION = 0.2  # a tuned loop's IAE must be below this share of holding still's
TUNE_MIN_SAMPLES = 1000  # … but never fewer samples: at 1 kHz, 0.3 s is a third of a 1 Hz sine


@dataclass
class TuningReport:
    config: PidConfig
    iae: float
    evaluations: int
    static_gain_um_per_v: float

    def as_dict(self) -> dict:
        return {"kp": self.config.kp, "ki": self.config.ki, "kd": self.config.kd,
                "lookahead": self.config.lookahead,
                "iae": self.iae, "evaluations": self.evaluations,
                "static_gain_um_per_v": self.static_gain_um_per_v}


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
             step: float = 0.7, backtrack: int = 0,
             progress: Callable[[int, float], None] | None = None
             ) -> tuple[np.ndarray | None, float, int, float]:
    """Nelder–Mead over log10-parameters ``x`` minimising the closed-loop IAE of
    ``build(10**x)`` on ``twin`` tracking ``reference``; returns (best 10**x or None, its IAE,
    evaluations, the IAE of holding still). The first ``settle_n`` reference samples are the
    settling phase, not scored. With ``backtrack`` = n, a start that tracks worse than holding
    still is scaled down a decade at a time, up to n times, before the search: from an
    unstable start every simplex vertex may be unstable too, and the "best" would be the
    mildest limit cycle."""
    from workbench.trials import Divergence, closed_loop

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
        e = ref[settle_n:] - cols["displacement"][1 + settle_n:]
        cost = float(np.sum(np.abs(e)) / info.rate_hz)
        if cost < best[0]:
            best = (cost, params)
        if progress is not None:
            progress(evals, best[0])
        return cost

    x0 = np.asarray(x0, dtype=np.float64)
    for _ in range(backtrack):
        if iae(x0) < stalled:
            break
        x0 = x0 - 1.0
    minimize(iae, x0, method="Nelder-Mead",
             options={"maxfev": max_evals, "xatol": 0.01, "fatol": 1e-9, "initial_simplex":
                      x0 + np.vstack([np.zeros(x0.size), step * np.eye(x0.size)])})
    return best[1], best[0], evals, stalled


def autotune_pid(make_twin: Callable[[], object], reference: np.ndarray, *, seed: int | None,
                 settle_n: int = 0, derivative: bool = True, max_evals: int = 120,
                 on_model: bool = False, lookahead: int = 0,
                 progress: Callable[[int, float], None] | None = None) -> TuningReport | None:
    """Tune kp, ki (and kd) on ``make_twin()`` plants for ``reference`` (control-rate samples;
    the first ``settle_n`` are the settling phase, not scored). ``on_model``: the twin is an
    identified model of a real stage; then None is returned when no candidate tracked even 5×
    better than holding still — a twin too poor to tune on, whose "best" gains diverged on the
    stage itself."""
    twin = make_twin()
    info = twin.info
    gain = static_gain(twin, seed)
    limits = Limits.of(info)
    # start: an integral loop of ~50 Hz bandwidth with a little proportional action
    x0 = np.log10([0.1 / abs(gain), 2 * math.pi * 50 / abs(gain)] +
                  ([1e-5 / abs(gain)] if derivative else []))

    def config_of(gains: np.ndarray) -> PidConfig:
        return PidConfig(kp=gains[0], ki=gains[1], kd=gains[2] if derivative else 0.0,
                         lookahead=lookahead)

    def build(gains: np.ndarray) -> PidController:
        return PidController(config_of(gains), limits, info.rate_hz)

    best, cost, evals, stalled = tune_iae(twin, reference, build, x0, seed=seed,
                                          settle_n=settle_n, max_evals=max_evals,
                                          backtrack=4, progress=progress)
    if on_model and (best is None or not cost < TRACKS_FRACTION * stalled):
        return None
    if best is None:  # nothing completed on a simulator twin: the slow integral start
        return TuningReport(config_of(10.0 ** x0), cost, evals, gain)
    return TuningReport(config_of(best), cost, evals, gain)


def rule_pid(plant, *, seed: int | None, bandwidth_fraction: float = 0.05
             ) -> tuple[PidConfig, dict]:
    """Without a model to tune on, a real stage gets a conservative integral-dominant PI from
    its measured static gain: an integral loop of rate·``bandwidth_fraction`` Hz (5 Hz at
    100 Hz), kp a tenth of the inverse gain. IAE tuning needs a twin (``--model``)."""
    gain = abs(static_gain(plant, seed, ramp_s=0.5))
    bandwidth = bandwidth_fraction * plant.info.rate_hz
    config = PidConfig(kp=0.1 / gain, ki=2 * math.pi * bandwidth / gain)
    return config, {"kp": config.kp, "ki": config.ki, "kd": 0.0, "iae": float("nan"),
                    "evaluations": 0, "static_gain_um_per_v": gain,
                    "method": f"rule: {bandwidth:g} Hz integral loop from the measured gain "
                              "(pass --model to tune by IAE on its twin)"}
