"""Gains checked on the device before a trial trusts them: a short, low-amplitude run with the
gains ramped up, stopped at the first sign of a growing oscillation, and backed off.

A twin is never the stage: gains tuned on an identified model can be unstable on the device
(the model's gain or delay wrong), and the divergence detector of a full trial would only
stop them once the stage swings past the reference's span. `verify_pid` therefore runs the
PID on the plant itself first: the reference ramps from rest to the trial's first position
with the gains at 30 %, then a sine of 5 % of the trial's span around it while the gains rise
linearly to 100 % over 60 % of the run and are held. The loop's envelope detector
(`workbench.loop.Divergence.with_envelope`: the error's half peak-to-peak over each window
growing 1.5× three windows in a row, past a quarter of that small sine's amplitude) stops it
at the first sign of trouble, and the loop brings the command safely to rest. Each failure
halves the gains, up to three times; gains that never pass are refused (`ConfigError`, exit 2).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from workbench.control.base import Limits
from workbench.control.pid import PidConfig, PidController
from workbench.errors import ConfigError
from workbench.loop import Divergence, closed_loop, raised_cosine

START_SCALE = 0.3
AMPLITUDE = 0.05  # of the trial's span
RAMP_S, CHECK_S = 0.3, 1.5
MIN_RAMP, MIN_CHECK = 30, 200  # samples, at any rate
BACKOFFS = 3


class RampedPid(PidController):
    """A PID whose gains follow ``schedule[k]`` × the configured ones at step k."""

    def __init__(self, config: PidConfig, limits: Limits, rate_hz: float, schedule: np.ndarray,
                 *, latency_periods: float = 0.0):
        super().__init__(config, limits, rate_hz, latency_periods=latency_periods)
        self.schedule, self.k = schedule, 0

    def step(self, *, reference, measurement: float) -> float:
        self.set_scale(float(self.schedule[min(self.k, self.schedule.size - 1)]))
        self.k += 1
        return super().step(reference=reference, measurement=measurement)


def verification_run(rest_um: float, reference: np.ndarray, rate_hz: float
                     ) -> tuple[np.ndarray, np.ndarray, float]:
    """(reference [um], gain schedule, the small sine's amplitude [um]) of the check, from the
    rest position and the trial's tracking reference."""
    n_ramp = max(MIN_RAMP, round(RAMP_S * rate_hz))
    n_check = max(MIN_CHECK, round(CHECK_S * rate_hz))
    r0 = float(reference[0])
    amplitude = max(AMPLITUDE * float(np.ptp(reference)), 1e-3)
    t = np.arange(1, n_check + 1) / rate_hz
    f = max(1.0, 4.0 * rate_hz / n_check / 2)  # a few periods within the check
    ref = np.concatenate([raised_cosine(rest_um, r0, n_ramp, n_ramp),
                          r0 + amplitude * np.sin(2 * math.pi * min(f, rate_hz / 20) * t)])
    rise = round(0.6 * n_check)
    schedule = np.concatenate([np.full(n_ramp, START_SCALE),
                               np.linspace(START_SCALE, 1.0, rise), np.ones(n_check - rise)])
    return ref, schedule, amplitude


def verify_pid(plant, config: PidConfig, reference: np.ndarray, *, seed: int | None,
               latency_periods: float = 0.0) -> tuple[PidConfig, dict]:
    """Check ``config`` on ``plant`` (see the module docstring); returns the gains that
    passed (backed off if needed) and what each attempt did.

    Raises
    ------
    ConfigError
        The gains oscillated at every back-off.
    """
    info = plant.info
    rest = plant.reset(seed)
    ref, schedule, amplitude = verification_run(rest.displacement_um, reference, info.rate_hz)
    divergence = Divergence.for_reference(ref, info.rate_hz).with_envelope(
        rate_hz=info.rate_hz, floor_um=0.25 * amplitude, window_s=0.005)
    attempts, tried = [], config
    for i in range(BACKOFFS + 1):
        pid = RampedPid(tried, Limits.of(info), info.rate_hz, schedule,
                        latency_periods=latency_periods)
        result = closed_loop(plant, pid, ref, seed=seed, divergence=divergence)
        reached = float(schedule[min(result.columns["t_ns"].size, schedule.size) - 1])
        attempts.append({"scale": 0.5 ** i, "status": result.status, "reason": result.reason,
                         "gain_scale_reached": reached})
        if result.status == "completed":
            return tried, {"passed": True, "amplitude_um": amplitude, "attempts": attempts,
                           "samples": int(ref.size)}
        if result.status != "diverged":  # a device fault or Ctrl-C: not a verdict on gains
            raise ConfigError(f"verifying the PID on {info.name} failed: {result.reason}")
        tried = dataclasses.replace(tried, kp=tried.kp * 0.5, ki=tried.ki * 0.5,
                                    kd=tried.kd * 0.5)
    raise ConfigError(f"the PID oscillated on {info.name} during its low-amplitude check at "
                      f"every back-off (kp {config.kp:.4g} V/um down to {tried.kp * 2:.4g}; "
                      f"last: {attempts[-1]['reason']}); the trial is not run — give smaller "
                      "--set kp=… ki=…, or identify a better model")
