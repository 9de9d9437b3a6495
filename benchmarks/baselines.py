"""Straightforward implementations the benchmarks (and a kernel test) compare against.

`ReferencePEA` steps the same equations as the numba kernel in plain Python, one float at a
time; `ode_rhs` writes them as one continuous-time ODE for `scipy.integrate.solve_ivp`.
Neither is used by the workbench itself.
"""

from __future__ import annotations

import math

import numpy as np

from workbench.plants import kernels as K


class ReferencePEA:
    """Pure-Python replica of `pea_run` for a noise-free sensor without delay."""

    def __init__(self, P: np.ndarray, S: np.ndarray):
        self.P, self.S = P.tolist(), S.tolist()

    def step(self, command: float) -> tuple[float, float, float, float]:
        P, S = self.P, self.S
        u = min(max(command, P[K.P_UMIN]), P[K.P_UMAX])
        u = S[K.S_UPREV] + min(max(u - S[K.S_UPREV], -P[K.P_SLEW]), P[K.P_SLEW])
        S[K.S_UPREV] = u
        for _ in range(int(P[K.P_NSUB])):
            va, vd = S[K.S_VA], S[K.S_VD]
            va_new = P[K.P_A00] * va + P[K.P_A01] * vd + P[K.P_AG0] * u
            S[K.S_VD] = P[K.P_A10] * va + P[K.P_A11] * vd + P[K.P_AG1] * u
            S[K.S_VA] = va_new
            dv, h = va_new - va, S[K.S_H]
            if dv != 0.0:
                c = P[K.P_BETA] * math.copysign(1.0, dv) + P[K.P_GAMMA] * (1.0 if h >= 0 else -1.0)
                gain = dv if abs(c * dv) < 1e-12 else -math.expm1(-c * dv) / c
                h += (P[K.P_ALPHAD] - c * h) * gain
                S[K.S_H] = h
            xs = P[K.P_D] * va_new - h
            x_in = xs
            for i in range(int(P[K.P_NC])):
                S[K.S_Z + i] += P[K.P_CA + i] * (P[K.P_CG + i] * xs - S[K.S_Z + i])
                x_in += S[K.S_Z + i]
            x, xd, w0 = S[K.S_X], S[K.S_XD], S[K.S_XIN]
            S[K.S_X] = (P[K.P_M00] * x + P[K.P_M01] * xd + P[K.P_MG0] * w0
                        + P[K.P_MR0] * (x_in - w0))
            S[K.S_XD] = (P[K.P_M10] * x + P[K.P_M11] * xd + P[K.P_MG1] * w0
                         + P[K.P_MR1] * (x_in - w0))
            S[K.S_XIN] = x_in
            f = K.PEA_S + K.SS_FILT
            S[f] += (P[K.PEA_P + K.SP_A] * (x - S[f])
                     + P[K.PEA_P + K.SP_R] * (S[K.S_X] - x))
        return u, S[K.PEA_S + K.SS_FILT], S[K.S_X], S[K.S_VA]


def ode_rhs(params, u_of_t):
    """dy/dt of the p753 chain for solve_ivp: y = [v, h, z_1..z_n, x, x', s]."""
    amp, hys, mech = params.amplifier, params.hysteresis, params.mechanics
    tau_a = 1 / (2 * math.pi * amp.bandwidth_hz)
    taus = params.creep.time_constants()
    g = params.creep.per_decade
    f, zeta = mech.loaded()
    w = 2 * math.pi * f
    ws = 2 * math.pi * params.sensor.bandwidth_hz
    n = len(taus)
    d = mech.gain_um_per_v

    def rhs(t, y):
        v, h = y[0], y[1]
        z = y[2:2 + n]
        x, xd, s = y[2 + n], y[3 + n], y[4 + n]
        dv = (u_of_t(t) - v) / tau_a
        dh = hys.alpha * d * dv - hys.beta_per_v * abs(dv) * h - hys.gamma_per_v * dv * abs(h)
        xs = d * v - h
        dz = [(g * xs - zi) / ti for zi, ti in zip(z, taus)]
        x_in = xs + sum(z)
        return [dv, dh, *dz, xd, w * w * (x_in - x) - 2 * zeta * w * xd, ws * (x - s)]

    return rhs, 5 + n
