"""Parts the foreign test stages share (`tests/stages/*.py`, plants behind ``--plant py:…``).

Each part is stepped on a fixed sub-grid with scalar Python floats (a few µs per sub-step: a
stage at 1 kHz with 8 sub-steps costs ~40 µs per period), its linear dynamics discretised
exactly for a input held over the sub-step.
"""

from __future__ import annotations

import math

import numpy as np

from workbench.plants.protocol import PlantInfo, Sample, SteppedPlant
from workbench.signals import Channel, Role

TRUE = Channel("true_displacement", "um", Role.TRUTH, "position of the stage now")


def lag(f_hz: float, dt: float) -> float:
    """The ZOH gain of a first-order low-pass: x += k (u − x), k = 1 − e^{−2π f dt}."""
    return -math.expm1(-2 * math.pi * f_hz * dt)


def mode(f_hz: float, zeta: float, dt: float) -> tuple[float, ...]:
    """Exact ZOH discretisation of x'' = ω²(w − x) − 2ζω x' over ``dt``: the entries of
    Φ (2×2) and Γ (2,) as (p00, p01, p10, p11, g0, g1)."""
    w = 2 * math.pi * f_hz
    M = np.zeros((3, 3))
    M[:2, :2] = [[0.0, 1.0], [-w * w, -2 * zeta * w]]
    M[1, 2] = w * w
    A = M * dt / 64.0
    E, term = np.eye(3), np.eye(3)
    for i in range(1, 18):
        term = term @ A / i
        E = E + term
    for _ in range(6):
        E = E @ E
    return (E[0, 0], E[0, 1], E[1, 0], E[1, 1], E[0, 2], E[1, 2])


class Mode:
    """A mechanical resonance driven by the quasi-static displacement w [um]."""

    def __init__(self, f_hz: float, zeta: float, dt: float):
        self.c = mode(f_hz, zeta, dt)
        self.x = self.v = 0.0

    def reset(self, x: float) -> None:
        self.x, self.v = x, 0.0

    def step(self, w: float) -> float:
        p00, p01, p10, p11, g0, g1 = self.c
        self.x, self.v = p00 * self.x + p01 * self.v + g0 * w, p10 * self.x + p11 * self.v + g1 * w
        return self.x


class Creep:
    """Parallel first-order creep stages: x_c = Σ c_i z_i, z_i → v with time constant τ_i."""

    def __init__(self, stages: tuple[tuple[float, float], ...], dt: float):
        self.gains = [c for c, _ in stages]
        self.alphas = [-math.expm1(-dt / tau) for _, tau in stages]
        self.z = [0.0] * len(stages)

    def reset(self, v: float) -> None:
        self.z = [v] * len(self.z)

    def step(self, v: float) -> float:
        out = 0.0
        for i, (c, a) in enumerate(zip(self.gains, self.alphas)):
            self.z[i] += a * (v - self.z[i])
            out += c * self.z[i]
        return out


class Play:
    """Prandtl–Ishlinskii hysteresis: Σ w_i play_{r_i}(v), play operators of thresholds r_i
    [V] (Brokate & Sprekels; Kuhnen, 2003): p_i ← max(v − r_i, min(v + r_i, p_i))."""

    def __init__(self, thresholds_v, weights):
        self.r = [float(r) for r in thresholds_v]
        self.w = [float(w) for w in weights]
        self.p = [0.0] * len(self.r)

    def reset(self, v: float) -> None:
        self.p = [v] * len(self.r)

    def step(self, v: float) -> float:
        out = 0.0
        for i, (r, w) in enumerate(zip(self.r, self.w)):
            p = self.p[i]
            p = v - r if v - r > p else (v + r if v + r < p else p)
            self.p[i] = p
            out += w * p
        return out


class Stage(SteppedPlant):
    """What the foreign stages share: a command range from 0 V, a slew limit, white noise on the
    reading and a ``true_displacement`` channel. A subclass builds its parts in ``__init__``
    (then calls `setup`), resets them in `_reset_parts` and steps them in ``step``."""

    def setup(self, *, name: str, rate_hz: float, substeps: int, noise_nm: float,
              max_v: float, parameters: dict, latency_s: float | None) -> float:
        """Set the common state and `info`; returns the sub-step [s]."""
        self.rate_hz, self.n, self.max_v = float(rate_hz), int(substeps), float(max_v)
        self.noise, self.slew = noise_nm * 1e-3, 2e5 / self.rate_hz
        self.info = PlantInfo(kind="plugin", name=name, rate_hz=self.rate_hz,
                              command_min_v=0.0, command_max_v=self.max_v, slew_v_per_s=2e5,
                              rest_v=0.0, simulated=True, channels=(TRUE,),
                              parameters={**parameters, "noise_nm": noise_nm},
                              latency_s=latency_s)
        return 1.0 / (self.rate_hz * self.n)

    def _reset_parts(self) -> None:
        raise NotImplementedError

    def reset(self, seed: int | None = None) -> Sample:
        self.rng = np.random.default_rng(seed)
        self.v = self.u = 0.0
        self.k = 0
        self._reset_parts()
        return Sample(0, 0.0, self._noisy(0.0), {TRUE.name: 0.0})

    def _applied(self, command_v: float) -> tuple[float, float]:
        """(the command held before, the one applied now: clipped and slew-limited) [V]; a
        non-finite command is refused."""
        if not math.isfinite(command_v):
            raise ValueError(f"command {command_v!r} is not a finite voltage")
        u = min(max(float(command_v), 0.0), self.max_v)
        u = min(max(u, self.u - self.slew), self.u + self.slew)
        held, self.u = self.u, u
        return held, u

    def _noisy(self, x: float) -> float:
        return x + self.noise * float(self.rng.standard_normal())

    def _sample(self, reading_um: float, true_um: float) -> Sample:
        self.k += 1
        return Sample(round(self.k * 1e9 / self.rate_hz), self.u, self._noisy(reading_um),
                      {TRUE.name: true_um})
