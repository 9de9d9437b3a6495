"""Stability margins of the PID loop on a linearised twin, and its closed-loop poles.

`workbench.control.pid.PidController` without saturation is a linear filter. In the loop's
timing (u(k) decided from y(k−1), held over period k; y(k) read at its end) and in powers of
q⁻¹, with Ts the period, a = Tf/(Tf + Ts) and c = kd(1 − a)/Ts:

    u(k) = F(q) r(k) − C(q) y(k),   C = Nc / Dc,   Dc = (1 − q⁻¹)(1 − a q⁻¹),
    Nc = q⁻¹ [ (kp(1 − q⁻¹) + ki Ts q⁻¹)(1 − a q⁻¹) + c (1 − q⁻¹)² ]

(the leading q⁻¹ is the period the controller waits for the reading). On a plant
A(q) y = B(q) u the loop gain is L = C·B/A, the closed-loop characteristic polynomial
Φ = A·Dc + B·Nc, and the loop is stable when every root of zⁿ Φ(z⁻¹) lies inside the unit
circle. The gain margin is 1/|L| where the phase of L crosses −180°, the phase margin 180° plus
the phase of L where |L| crosses 1 (the worst crossing of each), on a grid of 2048
frequencies up to Nyquist; the modulus margin is the least distance of L to −1 there.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

GRID = np.linspace(1e-4, math.pi, 2048)  # rad/sample
ZI = np.exp(-1j * GRID)


@dataclass(frozen=True)
class Margins:
    """Gain margin (×, inf when the phase never reaches −180°), phase margin [deg] (inf when
    |L| never crosses 1), the gain-crossover frequency [Hz], the modulus margin min|1 + L|
    (the distance of the loop's Nyquist curve to −1; 1/Ms, Ms the sensitivity peak) and
    whether the closed loop is stable (its poles' largest modulus, ``pole_radius``)."""

    gain: float
    phase_deg: float
    crossover_hz: float
    modulus: float
    pole_radius: float

    @property
    def stable(self) -> bool:
        return self.pole_radius < 1.0

    def meets(self, gain_min: float, phase_min_deg: float) -> bool:
        return self.stable and self.gain >= gain_min and self.phase_deg >= phase_min_deg

    def as_dict(self) -> dict:
        return {"gain_margin": self.gain, "phase_margin_deg": self.phase_deg,
                "crossover_hz": self.crossover_hz, "modulus_margin": self.modulus,
                "pole_radius": self.pole_radius}


def pid_polynomials(kp: float, ki: float, kd: float, n: float, rate_hz: float
                    ) -> tuple[np.ndarray, np.ndarray]:
    """(Nc, Dc) of the PID's feedback path on y, powers of q⁻¹ (see the module docstring)."""
    ts = 1.0 / rate_hz
    tf = kd / (kp * n) if kd > 0 and kp > 0 else 0.0
    a = tf / (tf + ts)
    c = kd * (1.0 - a) / ts
    pi = np.array([kp, ki * ts - kp])  # kp(1 − q⁻¹) + ki Ts q⁻¹
    lag = np.array([1.0, -a])
    nc = _add(np.convolve(pi, lag), c * np.array([1.0, -2.0, 1.0]))
    return np.concatenate([[0.0], nc]), np.convolve([1.0, -1.0], lag)


def closed_loop_radius(a: np.ndarray, b: np.ndarray, nc: np.ndarray, dc: np.ndarray) -> float:
    """The largest pole modulus of Φ = A·Dc + B·Nc (powers of q⁻¹)."""
    phi = _add(np.convolve(a, dc), np.convolve(b, nc))
    phi = np.trim_zeros(phi, "b")
    if phi.size < 2:
        return 0.0
    return float(np.max(np.abs(np.roots(phi))))


def response(num: np.ndarray, den: np.ndarray) -> np.ndarray:
    """num(q⁻¹)/den(q⁻¹) at q = e^{jω} on `GRID` (a plant's B/A, a controller's Nc/Dc)."""
    return np.polyval(num[::-1], ZI) / np.polyval(den[::-1], ZI)


def margins(a: np.ndarray, b: np.ndarray, nc: np.ndarray, dc: np.ndarray,
            rate_hz: float, *, plant: np.ndarray | None = None,
            controller: np.ndarray | None = None) -> Margins:
    """`Margins` of the loop C·B/A (``plant`` = B/A and ``controller`` = Nc/Dc on `GRID`
    when already computed)."""
    loop = ((response(b, a) if plant is None else plant)
            * (response(nc, dc) if controller is None else controller))
    mag = np.abs(loop)
    phase = np.unwrap(np.angle(loop))
    phase -= 2 * math.pi * np.round(phase[0] / (2 * math.pi))  # start in (−π, π]
    gm, pm, fc = math.inf, math.inf, 0.0
    for i in np.flatnonzero(np.diff(np.sign(phase + math.pi)) != 0):  # phase crossings
        gm = min(gm, 1.0 / _interp(phase, mag, i, -math.pi))
    for i in np.flatnonzero(np.diff(np.sign(mag - 1.0)) != 0):  # gain crossings
        margin = math.degrees(_interp(mag, phase, i, 1.0) + math.pi)  # unwrapped: no modulo
        if margin < pm:
            pm, fc = margin, float(_interp(mag, GRID, i, 1.0)) * rate_hz / (2 * math.pi)
    return Margins(gm, pm, fc, float(np.min(np.abs(1.0 + loop))),
                   closed_loop_radius(a, b, nc, dc))


def _interp(x: np.ndarray, y: np.ndarray, i: int, at: float) -> float:
    """y where x crosses ``at`` between samples i and i + 1 (linear)."""
    x0, x1 = x[i], x[i + 1]
    t = 0.0 if x1 == x0 else (at - x0) / (x1 - x0)
    return float(y[i] + t * (y[i + 1] - y[i]))


def _add(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """p + q as polynomials in q⁻¹ (coefficient i of power i)."""
    out = np.zeros(max(p.size, q.size))
    out[:p.size] += p
    out[:q.size] += q
    return out
