"""A stage read in the middle of each period (``--plant py:midperiod_stage:MidPeriodStage``).

Not a preset: the sensor samples the stage half a period before the reading is delivered at
the period's end (a converter triggered at mid-period). What that costs depends on how the
stage moves within the period: a fast stage settles under the held command and its mid-period
reading equals the end-of-period position (latency 0); this one, a large stack on a 150 Hz
amplifier (τ = 1.1 ms against a 1 ms period), is still moving. It declares the latency its own
step response shows — the area between the end-of-period position and the mid-period reading
over the final value, times the period (the difference of their mean delays, as the presets
compute theirs): 0.38 ms, not T/2. Prandtl–Ishlinskii hysteresis (six play operators), one
creep stage (3 % over 1 s), a well-damped 3 kHz mode (ζ = 0.3: a ringing mode would make the
two sample instants differ by its phase rather than by the motion), 3 nm of noise, 1 kHz. Put
this folder on ``PYTHONPATH``.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from stageparts import Creep, Mode, Play, Stage, lag

AMPLIFIER_HZ = 150.0


class MidPeriodStage(Stage):
    def __init__(self, rate_hz: float = 1000.0, noise_nm: float = 3.0, substeps: int = 10):
        if int(substeps) % 2:
            raise ValueError("substeps must be even: the sensor samples at the period's middle")
        dt = self.setup(name="midperiod_stage", rate_hz=rate_hz, substeps=substeps,
                        noise_nm=noise_nm, max_v=100.0, latency_s=None,
                        parameters={"hysteresis": "Prandtl–Ishlinskii, 6 play operators",
                                    "resonance_hz": 3000.0, "damping": 0.3,
                                    "sampled": "mid-period"})
        self.amp = lag(AMPLIFIER_HZ, dt)
        self.play = Play((0.0, 10.0, 20.0, 30.0, 45.0, 60.0), (0.15, 0.06, 0.04, 0.03, 0.02, 0.01))
        self.creep = Creep(((0.03, 1.0),), dt)
        self.mode = Mode(3000.0, 0.3, dt)
        self.info = replace(self.info, latency_s=self._latency())
        self.reset()

    def _latency(self) -> float:
        """The mid-period sample's latency from a step response, with the hysteresis linear
        and the creep off (they act alike on the sampled and the end-of-period position)."""
        saved = self.play, self.creep, self.noise
        self.play, self.creep, self.noise = Play((0.0,), (0.3,)), Creep((), 1.0), 0.0
        self.reset(0)
        block = [self.step(10.0) for _ in range(200)]
        self.play, self.creep, self.noise = saved
        end = np.array([s.states["true_displacement"] for s in block])
        read = np.array([s.displacement_um for s in block])
        return float(np.sum(end - read) / end[-1]) / self.rate_hz

    def _reset_parts(self) -> None:
        self.play.reset(0.0)
        self.creep.reset(0.0)
        self.mode.reset(0.0)

    def step(self, command_v: float):
        _, u = self._applied(command_v)
        x = sampled = self.mode.x
        for i in range(self.n):
            self.v += self.amp * (u - self.v)
            xs = self.play.step(self.v)
            x = self.mode.step(xs + self.creep.step(xs))
            if i == self.n // 2 - 1:
                sampled = x
        return self._sample(sampled, x)
