"""Relay-feedback autotuning (Åström & Hägglund, Automatica 20(5), 1984) on the plant itself.

A relay in the loop, u = u_b ± d switched on the sign of e = r₀ − y (with a hysteresis band
±ε against the sensor's noise), drives the stage into a limit cycle at the frequency where the
loop's phase is −180°: the ultimate point. Its period is T_u, and by the describing function
of a relay with hysteresis (N(a) = 4d/(πa) at an oscillation of amplitude a in y) the ultimate
gain is K_u = 4d / (π √(a² − ε²)). The PI then follows the Tyreus–Luyben rule, made for relay
data and more cautious than Ziegler–Nichols: kp = K_u / 3.2, T_i = 2.2 T_u (ki = kp / T_i).
The bias u_b is the command that holds r₀, found first with a slow integral loop, and it is
nudged each half-cycle so that the cycle stays centred on r₀ (an off-centre relay measures a
wrong amplitude). The relay's amplitude d is 2 % of the command range.
"""

from __future__ import annotations

import math

import numpy as np

from workbench.control.base import ControllerBase, Limits
from workbench.control.pid import PidConfig
from workbench.errors import ConfigError
from workbench.loop import Divergence, closed_loop, raised_cosine
from workbench.tuning.iae import static_gain

RELAY_FRACTION = 0.02  # d, of the command range
CYCLES = 8  # limit cycles to run; the last half are measured
MAX_S, MIN_SAMPLES = 4.0, 400
TL_GAIN, TL_INTEGRAL = 3.2, 2.2  # Tyreus–Luyben


class RelayController(ControllerBase):
    """u = u_b ± d on the sign of r − y(k−1), with hysteresis ±ε; u_b holds r₀ (an integral
    loop while ``approach``, then nudged each half-cycle by the mean error)."""

    name = "relay"
    channels = ()

    def __init__(self, u_bias: float, d: float, eps: float, ki_bias: float, limits: Limits,
                 approach_n: int):
        self.ub, self.d, self.eps, self.kb, self.limits = u_bias, d, eps, ki_bias, limits
        self.approach_n = approach_n
        self.internals = {}

    def reset(self, *, measurement: float, command: float) -> None:
        self.k, self.side, self.u, self.acc, self.n = 0, 1.0, command, 0.0, 0

    def step(self, *, reference, measurement: float) -> float:
        e = float(reference[0]) - measurement
        self.k += 1
        if self.k <= self.approach_n:  # an integral loop brings the stage to r₀ first
            self.ub += self.kb * e
            self.u = self.limits.clamp(self.ub, self.u)
            return self.u
        side = 1.0 if e > self.eps else -1.0 if e < -self.eps else self.side
        self.acc, self.n = self.acc + e, self.n + 1
        if side != self.side:  # a half-cycle ended: centre the cycle on r₀
            self.ub += 0.5 * self.kb * self.acc
            self.acc, self.n = 0.0, 0
        self.side = side
        self.u = self.limits.clamp(self.ub + side * self.d, self.u)
        return self.u


def ultimate_point(y: np.ndarray, d: float, eps: float, rate_hz: float
                   ) -> tuple[float, float, float]:
    """(K_u [V/um], T_u [s], a [um]) from the relay's limit cycle ``y`` (the measured part)."""
    yc = y - np.mean(y)
    ups = np.flatnonzero((yc[:-1] < 0) & (yc[1:] >= 0))
    if ups.size < 3:
        raise ConfigError("the relay experiment found no limit cycle (fewer than 2 full "
                          "cycles); the stage may not respond, or d is too small for its noise")
    period_s = float(np.mean(np.diff(ups))) / rate_hz
    a = (float(np.max(y[ups[0]:ups[-1]])) - float(np.min(y[ups[0]:ups[-1]]))) / 2
    if not a > eps:
        raise ConfigError(f"the relay's oscillation ({a:.3g} um) is within its hysteresis band "
                          f"({eps:.3g} um): no ultimate point to tune from")
    return 4 * d / (math.pi * math.sqrt(a * a - eps * eps)), period_s, a


def relay_pid(plant, reference: np.ndarray, *, seed: int | None,
              latency_periods: float = 0.0) -> tuple[PidConfig, dict]:
    """A PI by relay feedback on ``plant`` around the first value of ``reference`` [um]."""
    info = plant.info
    rate = info.rate_hz
    gain = abs(static_gain(plant, seed, ramp_s=0.5))
    rest = plant.reset(seed)
    r0 = float(reference[0])
    limits = Limits.of(info)
    d = RELAY_FRACTION * (info.command_max_v - info.command_min_v)
    noise = _rest_noise(plant, rest.command_v)
    eps = max(3.0 * noise, 1e-3)
    approach = max(round(0.5 * rate), 50)
    n = max(MIN_SAMPLES, round(MAX_S * rate))
    rest = plant.reset(seed)
    ref = np.concatenate([raised_cosine(rest.displacement_um, r0, approach, approach),
                          np.full(n, r0)])
    relay = RelayController(rest.command_v, d, eps, 0.2 / gain, limits, approach)
    result = closed_loop(plant, relay, ref, seed=seed,
                         divergence=Divergence(bound=d * gain * 20 + np.ptp(ref), samples=5))
    if result.status != "completed":
        raise ConfigError(f"the relay experiment on {info.name} stopped: {result.reason}")
    y = result.columns["displacement"][1 + approach:]
    ku, tu, a = ultimate_point(y[y.size // 2:], d, eps, rate)
    kp = ku / TL_GAIN
    ki = kp / (TL_INTEGRAL * tu)
    config = PidConfig(kp=kp, ki=ki, kd=0.0)
    return config, {"kp": kp, "ki": ki, "kd": 0.0, "iae": float("nan"), "evaluations": 0,
                    "static_gain_um_per_v": gain,
                    "method": "relay: Åström–Hägglund relay feedback on the plant, "
                              "Tyreus–Luyben PI (kp = Ku/3.2, Ti = 2.2 Tu)",
                    "relay_v": d, "hysteresis_um": eps, "oscillation_um": a,
                    "ultimate_gain_v_per_um": ku, "ultimate_period_s": tu,
                    "latency_periods": latency_periods}


def _rest_noise(plant, u_rest: float, n: int = 50) -> float:
    """The reading's standard deviation over ``n`` samples held at rest [um]."""
    block = plant.simulate(np.full(n, u_rest))
    y = block["displacement"]
    return float(np.std(y - np.polyval(np.polyfit(np.arange(n), y, 1), np.arange(n))))
