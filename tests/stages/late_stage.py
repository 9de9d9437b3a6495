"""A stage whose reading is late and whose timing jitters (``--plant py:late_stage:LateJitterStage``).

Not a preset: the reading is two periods old (one more than ``duhem_stage``) and 5 % of
readings a third period late; the sensor samples up to a sub-step (1/8 period) before or after
the period's end, and each command takes effect 0–2 sub-steps (up to 25 % of the period) into
its period, at random — the timing jitter of a host clock. It declares no latency:
`workbench train narmax` has to find it as the input delay. Prandtl–Ishlinskii hysteresis,
two creep stages, a 1.5 kHz mode (ζ = 0.04), 3 nm of noise, 1 kHz. Put this folder on
``PYTHONPATH``.
"""

from __future__ import annotations

import numpy as np
from stageparts import Creep, Mode, Play, lag

from workbench.plants.protocol import PlantInfo, Sample, SteppedPlant
from workbench.signals import Channel, Role

TRUE = Channel("true_displacement", "um", Role.TRUTH, "position of the stage now")


class LateJitterStage(SteppedPlant):
    def __init__(self, rate_hz: float = 1000.0, noise_nm: float = 3.0, substeps: int = 8,
                 delay_periods: int = 2, late_probability: float = 0.05):
        self.rate_hz, self.n = float(rate_hz), int(substeps)
        dt = 1.0 / (self.rate_hz * self.n)
        self.amp = lag(2500.0, dt)
        self.play = Play((0.0, 6.0, 14.0, 24.0, 36.0, 50.0), (0.14, 0.05, 0.04, 0.03, 0.02, 0.01))
        self.creep = Creep(((0.025, 0.5), (0.02, 10.0)), dt)
        self.mode = Mode(1500.0, 0.04, dt)
        self.noise, self.delay, self.late = noise_nm * 1e-3, int(delay_periods), late_probability
        self.info = PlantInfo(
            kind="plugin", name="late_stage", rate_hz=self.rate_hz, command_min_v=0.0,
            command_max_v=100.0, slew_v_per_s=2e5, rest_v=0.0, simulated=True, channels=(TRUE,),
            parameters={"hysteresis": "Prandtl–Ishlinskii, 6 play operators",
                        "resonance_hz": 1500.0, "damping": 0.04, "noise_nm": noise_nm,
                        "delay_periods": delay_periods, "late_probability": late_probability})
        self.reset()

    def reset(self, seed: int | None = None) -> Sample:
        self.rng = np.random.default_rng(seed)
        self.v = self.u = 0.0
        self.play.reset(0.0)
        self.creep.reset(0.0)
        self.mode.reset(0.0)
        self.past = [0.0] * (self.delay + 2)  # x(k), x(k−1), …
        self.k = 0
        return Sample(0, 0.0, self._noisy(0.0), {TRUE.name: 0.0})

    def _noisy(self, x: float) -> float:
        return x + self.noise * float(self.rng.standard_normal())

    def step(self, command_v: float) -> Sample:
        u = min(max(float(command_v), 0.0), 100.0)
        slew = 2e5 / self.rate_hz
        u = min(max(u, self.u - slew), self.u + slew)
        held, self.u = self.u, u
        lag_steps = int(self.rng.integers(0, 3))  # the command lands 0–2 sub-steps late
        x = early = self.mode.x
        for i in range(self.n):
            self.v += self.amp * ((held if i < lag_steps else u) - self.v)
            xs = self.play.step(self.v)
            x = self.mode.step(xs + self.creep.step(xs))
            if i == self.n - 2:
                early = x
        # the sample instant jitters by a sub-step around the period's end (before it: the
        # previous sub-step; after it: blended towards the next period's start, held here)
        jitter = self.rng.integers(-1, 2)
        sampled = early if jitter < 0 else x
        self.past = [sampled] + self.past[:-1]
        extra = 1 if self.rng.random() < self.late else 0
        self.k += 1
        return Sample(round(self.k * 1e9 / self.rate_hz), u, self._noisy(self.past[self.delay + extra]),
                      {TRUE.name: x})
