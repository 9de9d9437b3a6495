"""Automatic PID tuning by minimising the IAE in closed loop, the way `003_…` tuned its PI.

`autotune_pid` runs `workbench.tuning.iae.tune_iae` on a twin of the plant from a start derived
from the plant's static gain (a slow integral loop); a start that does not track (a payload's
low resonance can make even the slow integral loop limit-cycle) is first scaled down a decade
at a time. Every table's PID baseline is tuned this way, per reference, so the comparison is
against a well-tuned PID rather than a strawman. `rule_pid` is the conservative rule for a
real stage with no model to tune on.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from workbench.control.base import Limits
from workbench.control.pid import PidConfig, PidController
from workbench.tuning.iae import static_gain, tune_iae

TRACKS_FRACTION = 0.2  # a tuned loop's IAE must be below this share of holding still's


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
