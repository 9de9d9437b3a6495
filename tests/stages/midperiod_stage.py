"""A stage read in the middle of each period (``--plant py:midperiod_stage:MidPeriodStage``).

Not a preset: the sensor samples the stage half a period before the reading is delivered at
the period's end (a converter triggered at mid-period), so every reading is T/2 old — the
latency it declares. That is its latency only because the stage is still moving at the sample
instant: a large stack on a 60 Hz amplifier (τ = 2.7 ms against a 1 ms period), where a fast
stage would have settled within the period and its reading at mid-period would equal the one
at the end. Prandtl–Ishlinskii hysteresis (six play operators), one creep stage (3 % over
1 s), a 3 kHz mode (ζ = 0.05), 3 nm of noise, 1 kHz. Put this folder on ``PYTHONPATH``.
"""

from __future__ import annotations

import numpy as np
from stageparts import Creep, Mode, Play, lag

from workbench.plants.protocol import PlantInfo, Sample, SteppedPlant
from workbench.signals import Channel, Role

TRUE = Channel("true_displacement", "um", Role.TRUTH, "position of the stage now")


class MidPeriodStage(SteppedPlant):
    def __init__(self, rate_hz: float = 1000.0, noise_nm: float = 3.0, substeps: int = 10):
        self.rate_hz, self.n = float(rate_hz), int(substeps)
        if self.n % 2:
            raise ValueError("substeps must be even: the sensor samples at the period's middle")
        dt = 1.0 / (self.rate_hz * self.n)
        self.amp = lag(60.0, dt)
        self.play = Play((0.0, 10.0, 20.0, 30.0, 45.0, 60.0), (0.15, 0.06, 0.04, 0.03, 0.02, 0.01))
        self.creep = Creep(((0.03, 1.0),), dt)
        self.mode = Mode(3000.0, 0.05, dt)
        self.noise = noise_nm * 1e-3
        self.info = PlantInfo(
            kind="plugin", name="midperiod_stage", rate_hz=self.rate_hz, command_min_v=0.0,
            command_max_v=100.0, slew_v_per_s=2e5, rest_v=0.0, simulated=True, channels=(TRUE,),
            parameters={"hysteresis": "Prandtl–Ishlinskii, 6 play operators",
                        "resonance_hz": 3000.0, "damping": 0.05, "noise_nm": noise_nm,
                        "sampled": "mid-period"},
            latency_s=0.5 / self.rate_hz)
        self.reset()

    def reset(self, seed: int | None = None) -> Sample:
        self.rng = np.random.default_rng(seed)
        self.v = self.u = 0.0
        self.play.reset(0.0)
        self.creep.reset(0.0)
        self.mode.reset(0.0)
        self.k = 0
        return Sample(0, 0.0, self._read(0.0), {TRUE.name: 0.0})

    def _read(self, x: float) -> float:
        return x + self.noise * float(self.rng.standard_normal())

    def step(self, command_v: float) -> Sample:
        u = min(max(float(command_v), 0.0), 100.0)
        slew = 2e5 / self.rate_hz
        u = min(max(u, self.u - slew), self.u + slew)
        self.u = u
        x = sampled = self.mode.x
        for i in range(self.n):
            self.v += self.amp * (u - self.v)
            xs = self.play.step(self.v)
            x = self.mode.step(xs + self.creep.step(xs))
            if i == self.n // 2 - 1:
                sampled = x
        self.k += 1
        return Sample(round(self.k * 1e9 / self.rate_hz), u, self._read(sampled), {TRUE.name: x})
