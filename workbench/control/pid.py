"""PID/PI with output limits, anti-windup and a filtered derivative — the baseline.

Discrete, positional form at the control period Ts. The error compares the reference and the
measurement at the same instant, e(k) = r(t_k) − y(t_k), the textbook PID the papers use as
their baseline. (The loop hands every controller the reference for the *coming* measurement,
r(t_{k+1}), which a predictive controller aims at; a PID acting on it would get one period of
reference preview for free — worth 3–4× on `p753` at 10 kHz, see ``lookahead``.)

    u(k) = u0 + kp e(k) + I(k) + D(k)
    I(k+1) = I(k) + ki Ts e(k) + (Ts / Tt)(u_sat(k) − u(k))      (back-calculation)

and no integration while saturated with the error pushing further into the limit
(conditional integration): back-calculation alone lets the integral run to ki·e·Tt beyond
the limit under a large error.
    D(k) = a D(k−1) − kd (1 − a)(y(k−1) − y(k−2)) / Ts,  a = Tf / (Tf + Ts)

The derivative acts on the measurement (no kick on reference steps) through a first-order
filter of time constant Tf = kd / (kp N). The anti-windup tracking time Tt defaults to Ts·10.
``lookahead = 1`` uses e(k) = r(t_{k+1}) − y(t_k) instead: a one-period reference feedforward,
for an inner loop whose target is a planned trajectory (the stick–slip controller's stack).
``autotune_pid`` (`workbench.tuning.pid`) picks kp, ki, kd by minimising the IAE.

A reading with latency L (``latency_periods`` = L/Ts) measured the stage at t_k − L, so "the
same instant" is r(t_k − L): the error is e(k) = r(t_k − L) − y(t_k), the reference
interpolated between its samples (`workbench.control.aim.StageAim`); with L = 0 it is the
error above, bit for bit.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from workbench.control.aim import StageAim
from workbench.control.base import ControllerBase, Limits, internal
from workbench.errors import ConfigError


@dataclass(frozen=True)
class PidConfig:
    """Gains and filters of the PID (`001_…`'s baseline): kp [V/µm], ki [V/(µm·s)], kd
    [V·s/µm], the derivative filter N (Tf = kd / (kp·N)), the anti-windup tracking time in
    control periods, and one period of reference preview (``lookahead``)."""

    kp: float = 0.0  # V per um
    ki: float = 0.0  # V per um·s
    kd: float = 0.0  # V·s per um
    n: float = 10.0  # derivative filter: Tf = kd / (kp N)
    tracking_periods: float = 10.0  # anti-windup Tt in control periods
    lookahead: int = 0  # 0: e = r(t_k) − y(t_k); 1: r(t_{k+1}) − y(t_k), one period of preview

    def __post_init__(self) -> None:
        for name in ("kp", "ki", "kd"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ConfigError(f"PID gain {name} must be a finite number ≥ 0, got {v}")
        if not self.n > 0 or not self.tracking_periods > 0:
            raise ConfigError("PID needs a derivative filter N > 0 and a tracking time > 0")
        if self.lookahead not in (0, 1):
            raise ConfigError(f"PID lookahead is 0 (r and y at the same instant) or 1 (the "
                              f"reference one period ahead), got {self.lookahead}")


CHANNELS = (
    internal("error", "um", "r(t_k − L) − y(t_k), the reference at the instant the reading "
             "measured (L its latency)"),
    internal("integral", "V", "integral state after anti-windup"),
    internal("derivative", "V", "filtered derivative term"),
    internal("saturated", "", "1 when the output hit a limit"),
)


class PidController(ControllerBase):
    """A discrete PID with a filtered derivative and back-calculation anti-windup.

    Parameters
    ----------
    config : PidConfig
        Gains and filters.
    limits : Limits
        The command range [V] and slew limit.
    rate_hz : float
        Control rate [Hz].
    latency_periods : float
        The reading's latency in control periods: the error compares each reading with the
        reference at the instant it measured (`StageAim`); 0 compares it with r(t_k).
    """

    name = "pid"
    channels = CHANNELS
    preview = 1

    def __init__(self, config: PidConfig, limits: Limits, rate_hz: float, *,
                 latency_periods: float = 0.0):
        self.config, self.limits = config, limits
        self.ts = 1.0 / rate_hz
        self.aim = StageAim(latency_periods)
        c = config
        tf = c.kd / (c.kp * c.n) if c.kd > 0 and c.kp > 0 else 0.0
        self.a = tf / (tf + self.ts)
        self.kt = 1.0 / c.tracking_periods
        self.internals = {ch.name[4:]: 0.0 for ch in CHANNELS}
        self.set_scale(1.0)

    def set_scale(self, scale: float) -> None:
        """Use ``scale`` × the configured kp, ki, kd from the next step on (a gain ramp; the
        derivative filter, set by kd/kp, is unchanged). 1 gives the configured gains."""
        c = self.config
        self.kp, self.ki, self.kd = c.kp * scale, c.ki * scale, c.kd * scale

    def reset(self, *, measurement: float, command: float) -> None:
        self.u0 = command  # bumpless: start from the rest command
        self.i = 0.0
        self.d = 0.0
        self.y_prev = measurement
        self.r_prev = measurement  # the rest sample's reference is its measurement
        self.u = command
        self.aim.reset(measurement)

    def step(self, *, reference, measurement: float) -> float:
        c = self.config
        aim = self.aim  # the target of the coming measurement, r(t_{k+1} − L)
        ahead = aim.first(float(reference[0])) if aim.active else float(reference[0])
        e = (ahead if c.lookahead else self.r_prev) - measurement
        self.r_prev = ahead
        dy = (measurement - self.y_prev) / self.ts
        self.y_prev = measurement
        self.d = self.a * self.d - self.kd * (1.0 - self.a) * dy
        raw = self.u0 + self.kp * e + self.i + self.d
        u = self.limits.clamp(raw, self.u)
        pushing = (u != raw) and ((raw > u) == (e > 0))
        self.i += (0.0 if pushing else self.ki * self.ts * e) + self.kt * (u - raw)
        self.u = u
        it = self.internals
        it["error"], it["integral"], it["derivative"] = e, self.i, self.d
        it["saturated"] = 1.0 if u != raw else 0.0
        return u

    def describe(self) -> dict:
        return {"controller": self.name, "config": asdict(self.config),
                "latency_periods": self.aim.latency}
