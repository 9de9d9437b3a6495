"""A stage with Prandtl–Ishlinskii hysteresis (``--plant py:pi_stage:PrandtlIshlinskiiStage``).

Not a preset: eight play operators instead of Bouc–Wen, a 2 kHz first-order amplifier, two
creep stages (2 % over 0.3 s, 1.5 % over 8 s), a 2.5 kHz mode (ζ = 0.03), 2 nm of sensor noise,
and a reading taken at the end of each period (it declares a latency of 0). Put this folder on
``PYTHONPATH``.
"""

from __future__ import annotations

from stageparts import Creep, Mode, Play, Stage, lag

THRESHOLDS_V = (0.0, 8.0, 16.0, 24.0, 32.0, 40.0, 48.0, 56.0)
WEIGHTS_UM_PER_V = (0.12, 0.05, 0.04, 0.03, 0.02, 0.015, 0.01, 0.005)


class PrandtlIshlinskiiStage(Stage):
    def __init__(self, rate_hz: float = 1000.0, noise_nm: float = 2.0, substeps: int = 8,
                 resonance_hz: float = 2500.0, damping: float = 0.03):
        dt = self.setup(name="pi_stage", rate_hz=rate_hz, substeps=substeps, noise_nm=noise_nm,
                        max_v=100.0, latency_s=0.0,
                        parameters={"hysteresis": "Prandtl–Ishlinskii, 8 play operators",
                                    "resonance_hz": resonance_hz, "damping": damping})
        self.amp = lag(2000.0, dt)
        self.play = Play(THRESHOLDS_V, WEIGHTS_UM_PER_V)
        self.creep = Creep(((0.02, 0.3), (0.015, 8.0)), dt)
        self.mode = Mode(resonance_hz, damping, dt)
        self.reset()

    def _reset_parts(self) -> None:
        self.play.reset(0.0)
        self.creep.reset(0.0)
        self.mode.reset(0.0)

    def step(self, command_v: float):
        _, u = self._applied(command_v)
        x = self.mode.x
        for _ in range(self.n):
            self.v += self.amp * (u - self.v)
            xs = self.play.step(self.v)
            x = self.mode.step(xs + self.creep.step(xs))
        return self._sample(x, x)
