"""The linearised twin a robust tuner checks its gains on: an ARX model from a short
small-signal run around the reference's operating point.

`linearise` drives a fresh twin to the middle of the reference's span, excites it there with
white noise of a tenth of the span (in volts, through the measured static gain) and fits

    A(q) y(k) = B(q) u(k) + c,   A = 1 + a₁q⁻¹ + … + a_na q⁻ⁿᵃ,   B = q⁻ⁿᵏ (b₀ + … + b_nb q⁻ⁿᵇ)

by least squares (`workbench.models.delay.fit_arx`), with the input delay nk the record shows
(`workbench.models.delay.input_delay`): it matters for the margins. The model is of the *reading* the controller gets (latency
included), sampled as the loop samples it: u(k) held over period k, y(k) at its end. Hysteresis
makes the small-signal gain differ from the large-signal one (a reversal starts on the
steeper branch); the ensemble's ±50 % gain covers that.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from workbench.errors import ConfigError
from workbench.models.delay import fit_arx, input_delay

ORDERS = (3, 3)  # na, nb: the amplifier, sensor and (aliased) resonance of the presets
EXCITE_SAMPLES = 2000
SETTLE_SAMPLES = 300


@dataclass(frozen=True)
class LinearModel:
    """A discrete model of the twin's reading around its operating point.

    ``a`` (na + 1,) the denominator A(q⁻¹) with a[0] = 1; ``b`` (nk + nb + 1,) the numerator
    B(q⁻¹) with its leading zeros (the input delay); both in powers of q⁻¹, y in um and u in V.
    ``residual_um`` is the fit's residual RMS (noise and what is not linear), ``operating_v``
    and ``operating_um`` the point it was taken at, ``rate_hz`` the control rate.
    """

    a: np.ndarray
    b: np.ndarray
    rate_hz: float
    residual_um: float
    operating_v: float
    operating_um: float

    @property
    def delay(self) -> int:
        """Leading zero periods of B (the input delay nk)."""
        nz = np.flatnonzero(self.b)
        return int(nz[0]) if nz.size else self.b.size

    @property
    def static_gain(self) -> float:
        """B(1)/A(1) [um/V]."""
        return float(np.sum(self.b) / np.sum(self.a))

    def response(self, omega: np.ndarray) -> np.ndarray:
        """G(e^{jω}) at normalised frequencies ``omega`` [rad/sample], shape of omega."""
        zi = np.exp(-1j * np.asarray(omega))
        return np.polyval(self.b[::-1], zi) / np.polyval(self.a[::-1], zi)

    def as_dict(self) -> dict:
        return {"a": self.a.tolist(), "b": self.b.tolist(), "delay_periods": self.delay,
                "static_gain_um_per_v": self.static_gain, "residual_um": self.residual_um,
                "operating_v": self.operating_v, "operating_um": self.operating_um}


def linearise(twin, reference: np.ndarray, gain_um_per_v: float, *, seed: int | None,
              orders: tuple[int, int] = ORDERS) -> LinearModel:
    """Fit the small-signal model of ``twin`` (a fresh plant) around the middle of
    ``reference`` [um], with ``gain_um_per_v`` its measured static gain."""
    info = twin.info
    rest = twin.reset(seed)
    mid = float(np.mean(reference))
    span = max(float(np.ptp(reference)), 1e-3)
    g = gain_um_per_v if abs(gain_um_per_v) > 1e-12 else 1.0
    lo, hi = info.command_min_v, info.command_max_v
    u_op = min(hi, max(lo, rest.command_v + (mid - rest.displacement_um) / g))
    sigma = min(0.1 * span / abs(g), 0.05 * (hi - lo))
    rng = np.random.default_rng(None if seed is None else seed + 7)
    ramp = rest.command_v + (u_op - rest.command_v) * (
        1 - np.cos(np.pi * np.linspace(0, 1, SETTLE_SAMPLES))) / 2
    excite = np.clip(u_op + sigma * rng.standard_normal(EXCITE_SAMPLES), lo, hi)
    block = twin.simulate(np.concatenate([ramp, excite]))
    u = block["command"][SETTLE_SAMPLES:]  # as applied, after the slew limit
    y = block["displacement"][SETTLE_SAMPLES:]
    if not (np.all(np.isfinite(y)) and np.ptp(y) > 0):
        raise ConfigError(f"{info.name}: the twin's reading did not respond to the small-signal "
                          "test; it cannot be linearised for the margins")
    na, nb = orders
    nk = input_delay([(u, y)])[0]
    a, b, residual = fit_arx([(u - u.mean(), y - y.mean())], na=na, nb=nb, nk=nk)
    if not math.isfinite(residual):
        raise ConfigError(f"{info.name}: the small-signal fit failed")
    return LinearModel(a, b, info.rate_hz, residual, float(u_op), float(np.mean(y)))
