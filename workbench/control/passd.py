"""The stick–slip positioning controller of `004_…` (Fig. 2 and 5): coarse steps, then sub-steps.

The end-effector is the tracked output; the stack (PEA) only drags it. Two phases:

1. **One-step phase.** While the remaining end-effector error exceeds one step's travel
   Δ_step, the stack plays a sawtooth at ``step_hz`` (5 Hz in the paper): a slow edge the
   end-effector sticks to and a fast edge it slips over (reversed for backward moves). Each
   period's end-effector advance is measured and Δ_step is its running mean, so the switch
   does not rely on a friction model.
2. **Sub-step phase.** The end-effector reference r_ef becomes a stack target: through the
   inverse motion network F⁻¹ (eq. 11–13, ``--model`` an `inverse` pair) when given, else
   through the stick relation (the end-effector moves as the stack while they stick:
   target = y + (r_ef − y_ef), with the measured error, so it converges without a model).
   The target's acceleration and speed are bounded (``substep_um_per_s2``,
   ``substep_um_per_s``) so the end-effector is never jerked loose. The speed bound is the
   tight one: at speed v every control period steps the command by v·Ts, and through the
   amplifier's bandwidth ω_a that jerks the stack at ≈ v·Ts·ω_a²; on `passd` (1 kHz, 1.3 kHz
   amplifier) static friction holds the 20 g end-effector up to ≈ 2.5 m/s², i.e. v ≲ 37 µm/s.
   The stack tracks it with DL-MPC (eq. 4–6) on a NARMAX model of the stack (``pea_model``)
   or, without one, a PI from the stack's static gain measured on a twin.

A target that leaves the stack's stroke during the sub-step phase sends the controller back to
the one-step phase, or, when less than half a stroke remains, slips the stack back to the far
end of its stroke (the fast edge alone) and resumes sub-stepping. Internals logged: the phase
(1, 2), Δ_step, the stack target, the relative motion y_ef − y.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from workbench.control.base import ControllerBase, Limits, internal
from workbench.control.multistep_kernels import shift_in
from workbench.control.pid import PidConfig, PidController
from workbench.errors import ConfigError

# the sawtooth's voltages bound the stroke; the amplifier reaches a little beyond, which keeps
# sensor noise at the stroke's ends from triggering a slip-back
STROKE_TOLERANCE_UM = 0.2
CHANNELS = (
    internal("phase", "", "1 one-step (sawtooth), 2 sub-step, 3 slipping the stack back"),
    internal("step_travel", "um", "Δ_step: the measured end-effector advance per sawtooth"),
    internal("stack_target", "um", "the stack position the sub-step phase asks for"),
    internal("relative", "um", "end-effector − stack: slips show as jumps"),
)


@dataclass(frozen=True)
class PassdConfig:
    """The stick–slip positioning schedule of `004_…`: sawtooth steps at ``step_hz`` [Hz]
    between ``low_v`` and ``high_v`` [V], the fast edge ``fast_s`` [s], the sub-step phase's
    top speed [µm/s] and acceleration [µm/s²], the margin that enters it, the inner PI's
    bandwidth [Hz], and an optional stack model folder for DL-MPC."""

    step_hz: float = 5.0              # 004_…: sawtooth steps at 5 Hz
    low_v: float = 0.0                # sawtooth bottom and top
    high_v: float = 100.0
    fast_s: float = 0.002             # the edge the end-effector slips over
    substep_um_per_s: float = 20.0    # stack target: top speed in the sub-step phase …
    substep_um_per_s2: float = 2.0e5  # … and acceleration (0.2 m/s²)
    margin: float = 0.9               # enter the sub-step phase below margin·Δ_step
    bandwidth_hz: float = 40.0        # the PI inner loop without a stack model
    pea_model: str = ""               # models/NAME: a NARMAX of the stack, for DL-MPC

    def __post_init__(self) -> None:
        if not (self.step_hz > 0 and self.high_v > self.low_v and self.fast_s > 0
                and self.substep_um_per_s > 0 and self.substep_um_per_s2 > 0
                and 0 < self.margin <= 1
                and self.bandwidth_hz > 0):
            raise ConfigError("passd needs step_hz > 0, high_v > low_v, fast_s > 0, "
                              "substep_um_per_s > 0, substep_um_per_s2 > 0, 0 < margin ≤ 1 "
                              "and bandwidth_hz > 0")


class PassdController(ControllerBase):
    """Positions a stick–slip stage's end-effector (`004_…`): full steps while far, then
    sub-steps that track a planned stack target, the stack held by a PI or DL-MPC."""

    name = "passd"
    tracks = "end_effector"
    oscillation_check = False  # each slip drags the end-effector back: its error swings
    observes = True
    channels = CHANNELS
    preview = 1

    def __init__(self, limits: Limits, rate_hz: float, config: PassdConfig, *,
                 gain_um_per_v: float, motion=None, stack=None):
        """``motion``: an `inverse` model (F, F⁻¹) or None; ``stack``: a controller tracking a
        stack target (DL-MPC on a stack model) or None for the PI."""
        self.limits, self.config, self.rate_hz = limits, config, rate_hz
        self.ts = 1.0 / rate_hz
        self.gain = gain_um_per_v
        n = max(2, round(rate_hz / config.step_hz))
        self.n_fast = max(1, min(n - 1, round(config.fast_s * rate_hz)))
        self.n_period = n
        self.motion = motion
        if stack is None:
            g = abs(gain_um_per_v)
            # its target is planned by this controller for the coming sample: act on it now
            pi = PidConfig(kp=0.1 / g, ki=2 * math.pi * config.bandwidth_hz / g, lookahead=1)
            stack = PidController(pi, limits, rate_hz)
        self.stack = stack
        self.divergence_slack_um = 1.0 + abs(gain_um_per_v) * (config.high_v - config.low_v)
        if motion is not None:
            c = motion.config
            self.na, self.nb = c.na, c.nb
        self.internals = {ch.name[4:]: 0.0 for ch in CHANNELS}
        self._target = np.empty(1)  # the inner loop's reference, reused every period

    # the closed loop shows every sample before the step: the stack position is needed too
    def observe(self, sample) -> None:
        self.y = sample.displacement_um

    def reset(self, *, measurement: float, command: float) -> None:
        self.y_ef = measurement
        self.u = command
        self.phase = 0  # decided on the first step
        self.j = 0
        self.start_ef = measurement
        self.direction = 1.0
        self.travel = math.nan
        self.target = self.y
        self.hist_ef = np.full(max(getattr(self, "na", 0), 1), measurement)
        self.hist_y = np.full(max(getattr(self, "nb", 0), 1), self.y)

    def _stroke(self) -> tuple[float, float]:
        lo, hi = sorted((self.gain * self.config.low_v, self.gain * self.config.high_v))
        return lo, hi

    def _enter_substep(self) -> None:
        self.phase = 2
        self.target = self.y
        self.speed = 0.0
        self.stack.reset(measurement=self.y, command=self.u)

    def step(self, *, reference, measurement: float) -> float:
        r, y_ef, y = float(reference[0]), measurement, self.y
        e = r - y_ef
        if self.phase == 0:  # a target within the stroke needs no steps
            lo, hi = self._stroke()
            self.phase = 2 if lo - STROKE_TOLERANCE_UM <= y + e <= hi + STROKE_TOLERANCE_UM else 1
            if self.phase == 2:
                self._enter_substep()
            else:
                self.direction, self.j, self.start_ef = math.copysign(1.0, e), 0, y_ef
        if self.phase == 1:
            u = self._sawtooth(e, y_ef)
        elif self.phase == 3:
            u = self._recentre()
        else:
            u = self._substep(r, e, y_ef, y)
        shift_in(self.hist_ef, y_ef)
        shift_in(self.hist_y, y)
        u = self.limits.clamp(u, self.u)
        self.u = u
        it = self.internals
        it["phase"], it["step_travel"] = float(self.phase), self.travel
        it["stack_target"], it["relative"] = self.target, y_ef - y
        return u

    def _sawtooth(self, e: float, y_ef: float) -> float:
        c = self.config
        if self.j == self.n_period:  # a period done: measure the step, decide
            advance = abs(y_ef - self.start_ef)
            self.travel = advance if math.isnan(self.travel) else 0.5 * (self.travel + advance)
            if abs(e) < c.margin * self.travel or math.copysign(1.0, e) != self.direction:
                self._enter_substep()
                return self._substep_u(self.y)
            self.j, self.start_ef = 0, y_ef
        self.j += 1
        slow = self.n_period - self.n_fast
        lo, hi = c.low_v, c.high_v
        if self.direction > 0:  # slow rise (stick), fast fall (slip)
            frac = self.j / slow if self.j <= slow else 1.0 - (self.j - slow) / self.n_fast
        else:                   # fast rise (slip), slow fall (stick)
            frac = self.j / self.n_fast if self.j <= self.n_fast else \
                1.0 - (self.j - self.n_fast) / slow
        return lo + (hi - lo) * frac

    def _substep(self, r: float, e: float, y_ef: float, y: float) -> float:
        if self.motion is not None:  # F⁻¹(r_ef(k), y_ef(k−1…), y(k−1…)), eq. 11
            row = np.concatenate(([r], self.hist_ef[:self.na], self.hist_y[:self.nb]))[None]
            wanted = float(self.motion.stack_target(row)[0])
        else:
            wanted = y + e
        lo, hi = self._stroke()
        lo, hi = lo - STROKE_TOLERANCE_UM, hi + STROKE_TOLERANCE_UM
        if not lo <= wanted <= hi:  # beyond the stroke: step, or slip the stack back
            self.direction = math.copysign(1.0, e)
            if abs(e) > 0.5 * (hi - lo):
                self.phase, self.j, self.start_ef = 1, 0, y_ef
                return self._sawtooth(e, y_ef)
            self.phase, self.j = 3, 0
            return self._recentre()
        wanted = min(hi, max(lo, wanted))
        self._approach(wanted)
        return self._substep_u(y)

    def _recentre(self) -> float:
        """Half a sawtooth: the fast edge alone takes the stack to the far end of its stroke
        while the end-effector stays, then the sub-step phase resumes with a full stroke."""
        c = self.config
        start, end = (c.high_v, c.low_v) if self.direction > 0 else (c.low_v, c.high_v)
        self.j += 1
        if self.j > self.n_fast:
            self._enter_substep()
            return self._substep_u(self.y)
        return self.u + (end - self.u) * self.j / self.n_fast if self.j == 1 else \
            start + (end - start) * self.j / self.n_fast

    def _approach(self, wanted: float) -> None:
        """Move the stack target toward ``wanted`` with bounded acceleration and speed (the
        fastest approach that stops on it): the end-effector is dragged, never jerked, so it
        keeps sticking; slow references pass through with a lag of a few periods."""
        c, ts = self.config, self.ts
        gap = wanted - self.target
        v_stop = math.copysign(math.sqrt(2.0 * c.substep_um_per_s2 * abs(gap)), gap)
        v_want = min(c.substep_um_per_s, max(-c.substep_um_per_s, v_stop))
        dv = c.substep_um_per_s2 * ts
        self.speed += min(dv, max(-dv, v_want - self.speed))
        self.target += self.speed * ts

    def _substep_u(self, y: float) -> float:
        self._target[0] = self.target
        return self.stack.step(reference=self._target, measurement=y)

    def describe(self) -> dict:
        return {"controller": self.name, "config": asdict(self.config),
                "tracks": self.tracks, "stack_gain_um_per_v": self.gain,
                "sawtooth_samples": [self.n_period - self.n_fast, self.n_fast],
                "motion_model": None if self.motion is None else "inverse (F, F⁻¹)",
                "stack_controller": getattr(self.stack, "name", "pid")}
