"""A stage with strong creep and a low resonance (``--plant py:creep_stage:CreepResonanceStage``).

Not a preset: Bouc–Wen hysteresis on a 5 kHz amplifier, three creep stages of 5, 4 and 3 %
(τ = 0.05, 1 and 20 s: three times a preset's creep), a payload-like mode at 220 Hz (ζ = 0.05)
well inside a 2 kHz loop's band, and a 3 kHz sensor low-pass with 5 nm of noise; it declares the
filter's group delay, 1/(2π·3 kHz) = 53 µs, as its reading's latency. Put this folder on
``PYTHONPATH``.
"""

from __future__ import annotations

import math

from stageparts import Creep, Mode, Stage, lag

SENSOR_HZ = 3000.0


class CreepResonanceStage(Stage):
    def __init__(self, rate_hz: float = 2000.0, noise_nm: float = 5.0, substeps: int = 6,
                 resonance_hz: float = 220.0, damping: float = 0.05,
                 gain_um_per_v: float = 0.2):
        dt = self.setup(name="creep_stage", rate_hz=rate_hz, substeps=substeps,
                        noise_nm=noise_nm, max_v=120.0,
                        latency_s=1.0 / (2 * math.pi * SENSOR_HZ),
                        parameters={"hysteresis": "Bouc–Wen",
                                    "creep": "5 %, 4 %, 3 % at 0.05, 1, 20 s",
                                    "resonance_hz": resonance_hz, "damping": damping})
        self.amp, self.sensor = lag(5000.0, dt), lag(SENSOR_HZ, dt)
        self.d, self.alpha, self.beta = gain_um_per_v, 0.25, 0.015
        self.creep = Creep(((0.05, 0.05), (0.04, 1.0), (0.03, 20.0)), dt)
        self.mode = Mode(resonance_hz, damping, dt)
        self.reset()

    def _reset_parts(self) -> None:
        self.h = self.f = 0.0
        self.creep.reset(0.0)
        self.mode.reset(0.0)

    def step(self, command_v: float):
        _, u = self._applied(command_v)
        x = self.mode.x
        for _ in range(self.n):
            v0 = self.v
            self.v += self.amp * (u - self.v)
            dv = self.v - v0
            self.h += self.alpha * self.d * dv - self.beta * abs(dv) * self.h \
                - self.beta * dv * abs(self.h)
            xs = self.d * self.v - self.h
            x = self.mode.step(xs + self.creep.step(xs))
            self.f += self.sensor * (x - self.f)
        return self._sample(self.f, x)
