"""PID tuning that never hands out an unstable loop: IAE minimised over an ensemble of twins,
subject to stability margins.

`autotune_pid` (the default tuner) linearises the twin around the reference's operating point
(`workbench.tuning.linear`), spans what the twin does not know with an ensemble
(`workbench.tuning.ensemble`: static gain ×0.5 and ×1.5, one and two more periods of delay,
the declared resonance shifted, the model's residual as noise) and accepts only gains whose
closed loop is stable on every member with a gain margin ≥ 2 and a phase margin ≥ 40° on the
nominal one (`workbench.tuning.margins`). Among those it minimises the worst IAE in two
stages: Nelder–Mead over log-gains on the linear members alone (each evaluation a few hundred
microseconds), then a short Nelder–Mead on the twin itself (hysteresis, creep and all) from
there, each candidate scored by the worse of its twin's IAE and its members'. A twin on which
no gains meet the margins is refused with `ConfigError` (exit 2) rather than tuned to its
"best" unstable try.

`autotune_pid_iae` is the tuner before it — the twin's IAE alone, no margins (`--set
tuner=iae`), kept for comparisons and as the benchmark's baseline. `rule_pid` is the
conservative rule for a real stage with no model to tune on.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from workbench.control.base import Limits
from workbench.control.pid import PidConfig, PidController
from workbench.errors import ConfigError
from workbench.metrics import reference_at_readings
from workbench.tuning.ensemble import (EnsembleSpec, Member, build_members, member_iae,
                                       member_modulus, member_radius, nominal_margins,
                                       pid_response)
from workbench.tuning.iae import IaeRun, static_gain, tune_iae, tuning_window
from workbench.tuning.linear import linearise

TRACKS_FRACTION = 0.2  # a tuned loop's IAE must be below this share of holding still's
LINEAR_EVALS = 300  # Nelder–Mead on the linear members
TWIN_EVALS = 24  # … then on the twin itself


@dataclass
class TuningReport:
    config: PidConfig
    iae: float
    evaluations: int
    static_gain_um_per_v: float
    robust: dict = field(default_factory=dict)  # margins, members, ensemble (robust tuner)

    def as_dict(self) -> dict:
        return {"kp": self.config.kp, "ki": self.config.ki, "kd": self.config.kd,
                "lookahead": self.config.lookahead,
                "iae": self.iae, "evaluations": self.evaluations,
                "static_gain_um_per_v": self.static_gain_um_per_v, **self.robust}


def _start(gain: float, derivative: bool) -> np.ndarray:
    """log10 gains of the start: an integral loop of ~50 Hz bandwidth, a little kp (and kd)."""
    g = abs(gain) if abs(gain) > 1e-12 else 1.0
    return np.log10([0.1 / g, 2 * math.pi * 50 / g] + ([1e-5 / g] if derivative else []))


def _config(g: np.ndarray, derivative: bool, lookahead: int) -> PidConfig:
    """The PidConfig of gains ``g`` = (kp, ki[, kd])."""
    return PidConfig(kp=float(g[0]), ki=float(g[1]), kd=float(g[2]) if derivative else 0.0,
                     lookahead=lookahead)


class _Problem:
    """The robust tuner's objective over log10 gains: infeasible candidates (unstable on a
    member, or short of the margins on the nominal one) score above holding still by how far
    they miss; feasible ones their worst member's IAE, and in the second stage the worse of
    that and the twin's own."""

    def __init__(self, members: list[Member], spec: EnsembleSpec, run: IaeRun, *,
                 derivative: bool, lookahead: int, latency_periods: float, limits: Limits,
                 seed: int | None):
        self.members, self.spec, self.run = members, spec, run
        self.derivative, self.lookahead = derivative, lookahead
        self.latency, self.limits = latency_periods, limits
        self.rate = run.twin.info.rate_hz
        self.seed = 0 if seed is None else seed
        aimed = reference_at_readings(run.ref, latency_periods)
        self.aimed = np.append(aimed[1:], aimed[-1]) if lookahead else aimed
        self.linear_evals = self.twin_evals = 0
        self.best: tuple[float, np.ndarray | None] = (math.inf, None)

    def violation(self, x: np.ndarray) -> float:
        """0 for feasible gains, else how far they miss (dimensionless, > 0)."""
        gains, spec = 10.0 ** np.clip(x, -12, 12), self.spec
        worst = max(member_radius(gains, m, self.rate) for m in self.members)
        if not worst < spec.pole_radius_max:
            return 2.0 + 10.0 * (worst - spec.pole_radius_max)
        c = pid_response(gains, self.rate)
        closest = min(member_modulus(gains, m, self.rate, controller=c) for m in self.members)
        m = nominal_margins(gains, self.members[0], self.rate, controller=c)
        return (max(0.0, 1.0 - closest / spec.member_modulus)
                + max(0.0, 1.0 - m.gain / spec.gain_margin)
                + max(0.0, 1.0 - m.phase_deg / spec.phase_margin_deg))

    def linear_cost(self, x: np.ndarray) -> float:
        gains = 10.0 ** np.clip(x, -12, 12)
        self.linear_evals += 1
        miss = self.violation(x)
        if miss > 0:
            return self.run.stalled * (10.0 + miss)
        return max(member_iae(gains, m, self.aimed, self.run.settle_n, self.rate,
                              self.seed + i) for i, m in enumerate(self.members))

    def cost(self, x: np.ndarray) -> float:
        lin = self.linear_cost(x)
        if lin >= self.run.stalled * 10.0:
            return lin
        self.twin_evals += 1
        controller = PidController(_config(10.0 ** np.clip(x, -12, 12), self.derivative,
                                           self.lookahead), self.limits,
                                   self.rate, latency_periods=self.latency)
        twin, done = self.run.cost(controller)
        total = max(lin, twin)
        if done and total < self.best[0]:
            self.best = (total, np.array(x, dtype=np.float64))
        return total


def _feasible_start(problem: _Problem, x0: np.ndarray) -> np.ndarray:
    """The start ray scaled to half the largest feasible scale (bisection in log10 over
    10⁻⁶ … 10³ of the start); ConfigError when even the smallest is infeasible."""
    lo, hi = -6.0, 3.0
    if problem.violation(x0 + lo) > 0:
        raise ConfigError("no PID gains meet the margins on this twin (even gains a million "
                          "times below a 50 Hz integral loop are unstable on a member of the "
                          "ensemble or short of gain margin "
                          f"{problem.spec.gain_margin:g} / phase margin "
                          f"{problem.spec.phase_margin_deg:g}°); the trial is not run — check "
                          "the model (its static gain's sign, its fit) or give --set kp=… ki=…")
    if problem.violation(x0 + hi) == 0:
        return x0 + hi
    for _ in range(30):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if problem.violation(x0 + mid) == 0 else (lo, mid)
    return x0 + lo - math.log10(2.0)


def _nelder_mead(fn, x0: np.ndarray, *, evals: int, step: float) -> np.ndarray:
    """Nelder–Mead from ``x0`` with an initial simplex of ``step`` along each axis."""
    from scipy.optimize import minimize  # 0.3 s to import: only a tuned run pays it

    res = minimize(fn, x0, method="Nelder-Mead",
                   options={"maxfev": evals, "xatol": 0.005, "fatol": 1e-12, "initial_simplex":
                            x0 + np.vstack([np.zeros(x0.size), step * np.eye(x0.size)])})
    return np.asarray(res.x, dtype=np.float64)


def _resonance(info) -> tuple[tuple[float, float] | None, str | None]:
    """The resonance (frequency [Hz], damping) a plant declares, and a note on any guess."""
    params = info.parameters or {}
    derived = params.get("derived") or params.get("pea", {}).get("derived") or {}
    f = derived.get("loaded_resonance_hz", params.get("resonance_hz"))
    if not (isinstance(f, (int, float)) and math.isfinite(f) and f > 0):
        return None, None
    zeta = derived.get("loaded_damping", params.get("damping"))
    if isinstance(zeta, (int, float)) and math.isfinite(zeta) and zeta > 0:
        return (float(f), float(zeta)), None
    return (float(f), 0.05), "the plant declares no damping for its resonance: ζ = 0.05 assumed"


def autotune_pid(make_twin: Callable[[], object], reference: np.ndarray, *, seed: int | None,
                 settle_n: int = 0, derivative: bool = True, lookahead: int = 0,
                 latency_periods: float = 0.0, noise_um: float | None = None,
                 spec: EnsembleSpec = EnsembleSpec(), on_model: bool = False,
                 progress: Callable[[int, float], None] | None = None
                 ) -> TuningReport | None:
    """Robust kp, ki (and kd) for ``reference`` (control-rate samples; the first ``settle_n``
    are the settling phase, not scored) on twins from ``make_twin()``; see the module
    docstring. ``noise_um`` is the residual put on the members' readings (None: the
    linearisation's own residual); ``on_model``: the twin is an identified model of a real
    stage, and None is returned when the best gains track no better than 5× holding still
    on it (a twin too poor to tune on).

    Raises
    ------
    ConfigError
        No gains meet the margins, or none of those complete a run on the twin.
    """
    twin = make_twin()
    info = twin.info
    gain = static_gain(twin, seed)
    lin = linearise(make_twin(), tuning_window(reference, info.rate_hz, settle_n)[settle_n:],
                    gain, seed=seed)
    resonance, guess = _resonance(info)
    noise = lin.residual_um if noise_um is None else noise_um
    members, notes = build_members(lin, spec, noise_um=noise, resonance=resonance)
    notes = ([guess] if guess else []) + notes
    run = IaeRun.of(twin, reference, settle_n=settle_n, seed=seed,
                    latency_periods=latency_periods)
    problem = _Problem(members, spec, run, derivative=derivative, lookahead=lookahead,
                       latency_periods=latency_periods, limits=Limits.of(info), seed=seed)
    x = _feasible_start(problem, _start(lin.static_gain, derivative))
    x = _nelder_mead(problem.linear_cost, x, evals=LINEAR_EVALS, step=0.5)
    x = _nelder_mead(lambda v: _reported(problem, v, progress), x, evals=TWIN_EVALS,
                     step=-0.15)  # towards smaller gains: the linear optimum sits on a margin
    cost, best = problem.best
    if best is None:
        raise ConfigError(f"no PID gains that meet the margins complete a run on the twin of "
                          f"{info.name} without diverging; the trial is not run — check the "
                          "twin (or the model) or give --set kp=… ki=…")
    if on_model and not cost < TRACKS_FRACTION * run.stalled:
        return None
    gains = 10.0 ** best
    margins = nominal_margins(gains, members[0], info.rate_hz)
    robust = {"method": "robust: worst IAE over an ensemble of twins, within margins",
              "margins": margins.as_dict(), "ensemble": spec.as_dict(),
              "members": {m.name: {"pole_radius": member_radius(gains, m, info.rate_hz),
                                   "modulus_margin": member_modulus(gains, m, info.rate_hz)}
                          for m in members},
              "noise_um": noise, "linearised": lin.as_dict(), "notes": notes,
              "linear_evaluations": problem.linear_evals,
              "twin_evaluations": problem.twin_evals}
    return TuningReport(_config(gains, derivative, lookahead), cost, problem.twin_evals, gain,
                        robust)


def _reported(problem: _Problem, x: np.ndarray, progress) -> float:
    cost = problem.cost(x)
    if progress is not None:
        progress(problem.twin_evals, problem.best[0])
    return cost


def autotune_pid_iae(make_twin: Callable[[], object], reference: np.ndarray, *,
                     seed: int | None, settle_n: int = 0, derivative: bool = True,
                     max_evals: int = 120, on_model: bool = False, lookahead: int = 0,
                     latency_periods: float = 0.0,
                     progress: Callable[[int, float], None] | None = None
                     ) -> TuningReport | None:
    """The twin's IAE alone, no ensemble and no margins (the tuner before the robust one):
    kp, ki (and kd) on ``make_twin()`` plants for ``reference``, from a slow integral loop
    backed off a decade at a time while it tracks worse than holding still. ``on_model``: None
    when no candidate tracked even 5× better than holding still."""
    twin = make_twin()
    info = twin.info
    gain = static_gain(twin, seed)
    limits = Limits.of(info)
    x0 = _start(gain, derivative)

    def build(gains: np.ndarray) -> PidController:
        return PidController(_config(gains, derivative, lookahead), limits, info.rate_hz,
                             latency_periods=latency_periods)

    best, cost, evals, stalled = tune_iae(twin, reference, build, x0, seed=seed,
                                          settle_n=settle_n, max_evals=max_evals,
                                          backtrack=4, progress=progress,
                                          latency_periods=latency_periods)
    if on_model and (best is None or not cost < TRACKS_FRACTION * stalled):
        return None
    chosen = 10.0 ** x0 if best is None else best  # nothing completed: the slow start
    return TuningReport(_config(chosen, derivative, lookahead), cost, evals, gain,
                        {"method": "iae: the twin's IAE alone, no margins"})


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
