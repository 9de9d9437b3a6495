"""A stage with strong creep and a low resonance (``--plant py:creep_stage:CreepResonanceStage``).

Not a preset: Bouc–Wen hysteresis on a 5 kHz amplifier, three creep stages of 5, 4 and 3 %
(τ = 0.05, 1 and 20 s: three times a preset's creep), a payload-like mode at 220 Hz (ζ = 0.05)
well inside a 2 kHz loop's band, and a 3 kHz sensor low-pass with 5 nm of noise; it declares the
filter's group delay, 1/(2π·3 kHz) = 53 µs, as its reading's latency. Put this folder on
``PYTHONPATH``.
"""

from __future__ import annotations

import math

import numpy as np
from stageparts import Creep, Mode, lag

from workbench.plants.protocol import PlantInfo, Sample, SteppedPlant
from workbench.signals import Channel, Role

TRUE = Channel("true_displacement", "um", Role.TRUTH, "position of the stage now")
SENSOR_HZ = 3000.0


class CreepResonanceStage(SteppedPlant):
    def __init__(self, rate_hz: float = 2000.0, noise_nm: float = 5.0, substeps: int = 6,
                 resonance_hz: float = 220.0, damping: float = 0.05,
                 gain_um_per_v: float = 0.2):
        self.rate_hz, self.n = float(rate_hz), int(substeps)
        dt = 1.0 / (self.rate_hz * self.n)
        self.amp, self.sensor = lag(5000.0, dt), lag(SENSOR_HZ, dt)
        self.d, self.alpha, self.beta = gain_um_per_v, 0.25, 0.015
        self.creep = Creep(((0.05, 0.05), (0.04, 1.0), (0.03, 20.0)), dt)
        self.mode = Mode(resonance_hz, damping, dt)
        self.noise = noise_nm * 1e-3
        self.info = PlantInfo(
            kind="plugin", name="creep_stage", rate_hz=self.rate_hz, command_min_v=0.0,
            command_max_v=120.0, slew_v_per_s=2e5, rest_v=0.0, simulated=True, channels=(TRUE,),
            parameters={"hysteresis": "Bouc–Wen", "creep": "5 %, 4 %, 3 % at 0.05, 1, 20 s",
                        "resonance_hz": resonance_hz, "damping": damping, "noise_nm": noise_nm},
            latency_s=1.0 / (2 * math.pi * SENSOR_HZ))
        self.reset()

    def reset(self, seed: int | None = None) -> Sample:
        self.rng = np.random.default_rng(seed)
        self.v = self.u = self.h = self.f = 0.0
        self.creep.reset(0.0)
        self.mode.reset(0.0)
        self.k = 0
        return Sample(0, 0.0, self._read(), {TRUE.name: 0.0})

    def _read(self) -> float:
        return self.f + self.noise * float(self.rng.standard_normal())

    def step(self, command_v: float) -> Sample:
        u = min(max(float(command_v), 0.0), 120.0)
        slew = 2e5 / self.rate_hz
        u = min(max(u, self.u - slew), self.u + slew)
        self.u = u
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
        self.k += 1
        return Sample(round(self.k * 1e9 / self.rate_hz), u, self._read(), {TRUE.name: x})
