"""A stage whose reading is late and whose timing jitters (``--plant py:late_stage:LateJitterStage``).

Not a preset: the reading is two periods old (one more than ``duhem_stage``) and 5 % of
readings a third period late; a third of the time the sensor samples a sub-step (1/8 of the
period) before the period's end, and each command takes effect 0–2 sub-steps (up to 25 % of
the period) into its period, at random — the timing jitter of a host clock. It declares no latency:
`workbench train narmax` has to find it as the input delay. Prandtl–Ishlinskii hysteresis,
two creep stages, a 1.5 kHz mode (ζ = 0.04), 3 nm of noise, 1 kHz. Put this folder on
``PYTHONPATH``.
"""

from __future__ import annotations

from stageparts import Creep, Mode, Play, Stage, lag


class LateJitterStage(Stage):
    def __init__(self, rate_hz: float = 1000.0, noise_nm: float = 3.0, substeps: int = 8,
                 delay_periods: int = 2, late_probability: float = 0.05):
        dt = self.setup(name="late_stage", rate_hz=rate_hz, substeps=substeps,
                        noise_nm=noise_nm, max_v=100.0, latency_s=None,
                        parameters={"hysteresis": "Prandtl–Ishlinskii, 6 play operators",
                                    "resonance_hz": 1500.0, "damping": 0.04,
                                    "delay_periods": delay_periods,
                                    "late_probability": late_probability})
        self.amp = lag(2500.0, dt)
        self.play = Play((0.0, 6.0, 14.0, 24.0, 36.0, 50.0), (0.14, 0.05, 0.04, 0.03, 0.02, 0.01))
        self.creep = Creep(((0.025, 0.5), (0.02, 10.0)), dt)
        self.mode = Mode(1500.0, 0.04, dt)
        self.delay, self.late = int(delay_periods), late_probability
        self.reset()

    def _reset_parts(self) -> None:
        self.play.reset(0.0)
        self.creep.reset(0.0)
        self.mode.reset(0.0)
        self.past = [0.0] * (self.delay + 2)  # the sampled positions, newest first

    def step(self, command_v: float):
        held, u = self._applied(command_v)
        lands = int(self.rng.integers(0, 3))  # the command takes effect 0–2 sub-steps late
        x = early = self.mode.x
        for i in range(self.n):
            self.v += self.amp * ((held if i < lands else u) - self.v)
            xs = self.play.step(self.v)
            x = self.mode.step(xs + self.creep.step(xs))
            if i == self.n - 2:
                early = x
        # the sample instant jitters: a sub-step early a third of the time
        self.past = [early if self.rng.integers(0, 3) == 0 else x] + self.past[:-1]
        extra = 1 if self.rng.random() < self.late else 0
        return self._sample(self.past[self.delay + extra], x)
