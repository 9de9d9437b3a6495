"""A stage with Prandtl–Ishlinskii hysteresis (``--plant py:pi_stage:PrandtlIshlinskiiStage``).

Not a preset: eight play operators instead of Bouc–Wen, a 2 kHz first-order amplifier, two
creep stages (2 % over 0.3 s, 1.5 % over 8 s), a 2.5 kHz mode (ζ = 0.03), 2 nm of sensor noise,
and a reading taken at the end of each period (it declares a latency of 0). Put this folder on
``PYTHONPATH``.
"""

from __future__ import annotations

import numpy as np
from stageparts import Creep, Mode, Play, lag

from workbench.plants.protocol import PlantInfo, Sample, SteppedPlant
from workbench.signals import Channel, Role

TRUE = Channel("true_displacement", "um", Role.TRUTH, "position of the stage now")
THRESHOLDS_V = (0.0, 8.0, 16.0, 24.0, 32.0, 40.0, 48.0, 56.0)
WEIGHTS_UM_PER_V = (0.12, 0.05, 0.04, 0.03, 0.02, 0.015, 0.01, 0.005)


class PrandtlIshlinskiiStage(SteppedPlant):
    def __init__(self, rate_hz: float = 1000.0, noise_nm: float = 2.0, substeps: int = 8,
                 resonance_hz: float = 2500.0, damping: float = 0.03):
        self.rate_hz, self.n = float(rate_hz), int(substeps)
        dt = 1.0 / (self.rate_hz * self.n)
        self.amp = lag(2000.0, dt)
        self.play = Play(THRESHOLDS_V, WEIGHTS_UM_PER_V)
        self.creep = Creep(((0.02, 0.3), (0.015, 8.0)), dt)
        self.mode = Mode(resonance_hz, damping, dt)
        self.noise = noise_nm * 1e-3
        self.info = PlantInfo(
            kind="plugin", name="pi_stage", rate_hz=self.rate_hz, command_min_v=0.0,
            command_max_v=100.0, slew_v_per_s=2e5, rest_v=0.0, simulated=True, channels=(TRUE,),
            parameters={"hysteresis": "Prandtl–Ishlinskii, 8 play operators",
                        "resonance_hz": resonance_hz, "damping": damping, "noise_nm": noise_nm},
            latency_s=0.0)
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
        x = self.mode.x
        for _ in range(self.n):
            self.v += self.amp * (u - self.v)
            xs = self.play.step(self.v)
            x = self.mode.step(xs + self.creep.step(xs))
        self.k += 1
        return Sample(round(self.k * 1e9 / self.rate_hz), u, self._read(x), {TRUE.name: x})
