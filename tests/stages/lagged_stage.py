"""A first-order stage read ``delay`` periods late (``--plant py:lagged_stage:LaggedStage``):
y(k) = x(k − d) + noise, x(k) = p x(k − 1) + (1 − p) g u(k). The tests set its gain and delay
to make a twin that is wrong about them, or a stage no PID can hold (g < 0)."""

from __future__ import annotations

import numpy as np

from workbench.plants.protocol import PlantInfo, Sample, SteppedPlant


class LaggedStage(SteppedPlant):
    def __init__(self, gain: float = 0.2, delay: int = 1, pole: float = 0.3,
                 noise_um: float = 0.002, rate_hz: float = 1000.0):
        self.g, self.d, self.p, self.noise = float(gain), int(delay), float(pole), noise_um
        self.info = PlantInfo(kind="plugin", name=f"lagged g={gain} d={delay}",
                              rate_hz=float(rate_hz), command_min_v=0.0, command_max_v=100.0,
                              rest_v=0.0, parameters={"gain": gain, "delay": delay})
        self.reset()

    def reset(self, seed=None):
        self.rng = np.random.default_rng(seed)
        self.x, self.past, self.k = 0.0, [0.0] * (self.d + 1), 0
        return Sample(0, 0.0, 0.0, {})

    def step(self, command_v):
        if not np.isfinite(command_v):
            raise ValueError(f"command {command_v!r} is not a finite voltage")
        u = min(max(float(command_v), 0.0), 100.0)
        self.x = self.p * self.x + (1 - self.p) * self.g * u
        self.past = [self.x] + self.past[:-1]
        self.k += 1
        y = self.past[self.d] + self.noise * float(self.rng.standard_normal())
        return Sample(self.k * self.info.period_ns, u, y, {})
