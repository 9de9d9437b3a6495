"""Numba kernels that integrate the actuator physics on the fine grid.

Why numba: Bouc–Wen hysteresis is a nonlinear recursion, so it cannot be vectorised in numpy,
and a Python loop runs ~100x too slow for 20–100 kHz grids. Both ``step`` and ``simulate`` call
the same kernel (``step`` with a length-1 array), which is what makes them bit-identical.

Parameters and states live in flat float64 arrays, addressed by the offsets below, so one call
carries everything with a handful of arguments (dispatch overhead matters for ``step``).
Equations: docs/plants.md.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from workbench.expm import expm

MAX_CREEP = 8
QUEUE = 8  # sensor samples in flight; bounds delay_periods + jitter

# --- PEA parameters (P) ---
P_UMIN, P_UMAX, P_SLEW, P_NSUB = 0, 1, 2, 3
P_A00, P_A01, P_A10, P_A11, P_AG0, P_AG1 = 4, 5, 6, 7, 8, 9  # amplifier ZOH matrices
P_ALPHAD, P_BETA, P_GAMMA, P_D = 10, 11, 12, 13  # Bouc–Wen, static gain
P_M00, P_M01, P_M10, P_M11, P_MG0, P_MG1 = 14, 15, 16, 17, 18, 19  # mechanics, FOH
P_MR0, P_MR1 = 20, 21  # mechanics: response to the input's ramp over the step
P_KINV = 22  # compliance [um/N], for a reaction force on the stack
P_NC = 23
P_CA = 24  # creep: 1 - exp(-dt/tau_i), MAX_CREEP entries
P_CG = P_CA + MAX_CREEP  # creep gains
P_H0 = P_CG + MAX_CREEP  # hysteresis state at rest (0 for a virgin stage): x_s is zero there
PEA_P = P_H0 + 1
# --- sensor parameters, relative to a sensor's offset ---
SP_A, SP_SIGMA, SP_LSB, SP_EVERY, SP_DELAY, SP_JITTER, SP_R = 0, 1, 2, 3, 4, 5, 6
SENSOR_P = 7
# --- friction parameters (stick–slip), relative to its offset ---
FP_INV_M, FP_FC, FP_FS, FP_VS, FP_S0, FP_S1, FP_S2, FP_DT, FP_ZBA = 0, 1, 2, 3, 4, 5, 6, 7, 8
FRICTION_P = 9

# --- PEA states (S) ---
S_UPREV, S_VA, S_VD, S_H, S_X, S_XD, S_COUNT, S_XIN, S_XPREV = 0, 1, 2, 3, 4, 5, 6, 7, 8
S_Z = 9
PEA_S = S_Z + MAX_CREEP
# --- sensor states, relative ---
SS_FILT, SS_MEAS, SS_HEAD, SS_LEN = 0, 1, 2, 3
SS_ARRIVE = 4
SS_VALUE = SS_ARRIVE + QUEUE
SENSOR_S = SS_VALUE + QUEUE
# --- end-effector states, relative: position [m], velocity [m/s], bristle [m], force [N],
# position before the last step [m] ---
ES_Y, ES_V, ES_Z, ES_F, ES_YPREV = 0, 1, 2, 3, 4
EFFECTOR_S = 5


@numba.njit(cache=True, inline="always")
def _apply_limits(P, S, command):
    """Clip to the amplifier range, then limit the change per control period (slew)."""
    u = min(max(command, P[P_UMIN]), P[P_UMAX])
    du = u - S[S_UPREV]
    slew = P[P_SLEW]
    if du > slew:
        u = S[S_UPREV] + slew
    elif du < -slew:
        u = S[S_UPREV] - slew
    S[S_UPREV] = u
    return u


@numba.njit(cache=True, inline="always")
def _pea_substep(P, S, u, reaction_um):
    """Advance the stack one fine step with the applied command ``u`` held (ZOH).

    ``reaction_um`` is an external force expressed as the static deflection it causes
    (F / k); zero for a free stack.
    """
    va, vd = S[S_VA], S[S_VD]
    va_new = P[P_A00] * va + P[P_A01] * vd + P[P_AG0] * u
    S[S_VD] = P[P_A10] * va + P[P_A11] * vd + P[P_AG1] * u
    S[S_VA] = va_new
    # Bouc–Wen, n = 1, integrated exactly along the step: with fixed signs of dv and h,
    # dh/dv = αd − c·h, c = β·sign(dv) + γ·sign(h)  =>  h += (αd − c·h)(1 − e^{−c·dv}) / c.
    dv = va_new - va
    h = S[S_H]
    if dv != 0.0:
        c = P[P_BETA] * (1.0 if dv > 0.0 else -1.0) + P[P_GAMMA] * (1.0 if h >= 0.0 else -1.0)
        cdv = c * dv
        if abs(cdv) < 1e-12:
            gain = dv
        else:
            gain = -math.expm1(-cdv) / c
        h = h + (P[P_ALPHAD] - c * h) * gain
        S[S_H] = h
    xs = P[P_D] * va_new - (h - P[P_H0])
    # Creep: first-order stages z_i' = (g_i·x_s − z_i) / τ_i, exact for x_s held.
    x_in = xs
    for i in range(int(P[P_NC])):
        z = S[S_Z + i]
        z += P[P_CA + i] * (P[P_CG + i] * xs - z)
        S[S_Z + i] = z
        x_in += z
    x_in -= reaction_um
    # Mechanics with a first-order hold: the input ramps from its previous value to x_in over
    # the step, which removes the half-step lag a zero-order hold would add.
    x, xd, w0 = S[S_X], S[S_XD], S[S_XIN]
    ramp = x_in - w0
    S[S_X] = P[P_M00] * x + P[P_M01] * xd + P[P_MG0] * w0 + P[P_MR0] * ramp
    S[S_XD] = P[P_M10] * x + P[P_M11] * xd + P[P_MG1] * w0 + P[P_MR1] * ramp
    S[S_XIN] = x_in
    S[S_XPREV] = x
    S[S_COUNT] += 1.0


@numba.njit(cache=True, inline="always")
def _sense(P, po, S, so, x_prev, x, count, noise, uniform, cursor):
    """Sensor at parameter offset ``po`` / state offset ``so``: low-pass (first-order hold of
    its input, which moved from ``x_prev`` to ``x``), then at its sample instants add noise,
    quantise, and queue the sample with its (jittered) delay; finally deliver every sample
    that has arrived by fine step ``count``."""
    f = S[so + SS_FILT]
    S[so + SS_FILT] = f + P[po + SP_A] * (x_prev - f) + P[po + SP_R] * (x - x_prev)
    every = P[po + SP_EVERY]
    if count % every == 0.0:
        value = S[so + SS_FILT] + P[po + SP_SIGMA] * noise[cursor[0]]
        cursor[0] += 1
        lsb = P[po + SP_LSB]
        if lsb > 0.0:
            value = math.floor(value / lsb + 0.5) * lsb
        delay = P[po + SP_DELAY]
        if P[po + SP_JITTER] > 0.0:
            if uniform[cursor[1]] < P[po + SP_JITTER]:
                delay += 1.0
            cursor[1] += 1
        n = int(S[so + SS_LEN])
        slot = (int(S[so + SS_HEAD]) + n) % QUEUE
        S[so + SS_ARRIVE + slot] = count + delay * every
        S[so + SS_VALUE + slot] = value
        S[so + SS_LEN] = n + 1
    while S[so + SS_LEN] > 0.0:
        head = int(S[so + SS_HEAD])
        if S[so + SS_ARRIVE + head] > count:
            break
        S[so + SS_MEAS] = S[so + SS_VALUE + head]
        S[so + SS_HEAD] = (head + 1) % QUEUE
        S[so + SS_LEN] -= 1.0


@numba.njit(cache=True)
def pea_run(P, S, commands, out, noise, uniform, cursor):
    """Shape: commands (n,) [V] -> out (n, 4): applied command [V], measurement [um],
    true displacement [um], stack voltage [V].

    ``P`` is `packing.pack_pea`'s array, ``S`` the state (PEA_S + SENSOR_S,), advanced in
    place; ``noise`` and ``uniform`` are `RandomStreams`' draws, read at ``cursor`` (2,) int64,
    which advances."""
    nsub = int(P[P_NSUB])
    for k in range(commands.shape[0]):
        u = _apply_limits(P, S, commands[k])
        for _ in range(nsub):
            _pea_substep(P, S, u, 0.0)
            _sense(P, PEA_P, S, PEA_S, S[S_XPREV], S[S_X], S[S_COUNT], noise, uniform,
                   cursor)
        out[k, 0] = u
        out[k, 1] = S[PEA_S + SS_MEAS]
        out[k, 2] = S[S_X]
        out[k, 3] = S[S_VA]


@numba.njit(cache=True, inline="always")
def _friction_force(P, fo, S, eo, v_rel):
    """Elasto-plastic LuGre friction (Dupont et al. 2002) on the end-effector, for relative
    sliding velocity ``v_rel`` [m/s]:

        dz/dt = v (1 − α(z, v) σ0 z / g(v)),   g(v) = F_c + (F_s − F_c) e^{−(v/v_s)²}
        F = σ0 z + σ1 dz/dt + σ2 v

    α = 0 while the bristle deflection |z| is below the breakaway z_ba (pure elastic stick) or
    unloading, rising smoothly to 1 at z_ss = g/σ0. Plain LuGre (α ≡ 1) drifts under the small
    oscillating forces every ZOH command step excites: the end-effector would creep behind a
    slowly moving stack. z is integrated exactly for v and α held over the step.
    """
    s0, dt = P[fo + FP_S0], P[fo + FP_DT]
    fc, fs, vs = P[fo + FP_FC], P[fo + FP_FS], P[fo + FP_VS]
    z = S[eo + ES_Z]
    g = fc + (fs - fc) * math.exp(-(v_rel / vs) ** 2)
    z_ss, z_ba = g / s0, P[fo + FP_ZBA]
    az = abs(z)
    if v_rel * z <= 0.0 or az <= z_ba:
        alpha = 0.0
    elif az >= z_ss:
        alpha = 1.0
    else:
        alpha = 0.5 + 0.5 * math.sin(math.pi * (az - 0.5 * (z_ss + z_ba)) / (z_ss - z_ba))
    rate = alpha * s0 * abs(v_rel) / g  # 1/s
    if rate * dt < 1e-9:
        z_new = z + v_rel * dt
    else:
        z_target = v_rel / rate
        z_new = z_target + (z - z_target) * math.exp(-rate * dt)
    zdot = (z_new - z) / dt
    S[eo + ES_Z] = z_new
    return s0 * z_new + P[fo + FP_S1] * zdot + P[fo + FP_S2] * v_rel


@numba.njit(cache=True)
def stickslip_run(P, S, commands, out, noise, uniform, cursor, po2, so2, fo, eo):
    """Stack + driving object, end-effector coupled by friction (semi-implicit Euler).

    Shape: commands (n,) [V] -> out (n, 6): applied command [V], stack measurement [um],
    true stack displacement [um], stack voltage [V], end-effector measurement [um],
    true end-effector displacement [um]. ``po2``/``so2``: parameter and state offsets of the
    end-effector sensor; ``fo``: friction parameters; ``eo``: end-effector states.
    """
    nsub = int(P[P_NSUB])
    dt = P[fo + FP_DT]
    inv_m = P[fo + FP_INV_M]
    kinv = P[P_KINV]
    for k in range(commands.shape[0]):
        u = _apply_limits(P, S, commands[k])
        for _ in range(nsub):
            # the end-effector pulls back on the stack with the friction it receives
            x_old = S[S_X]
            _pea_substep(P, S, u, S[eo + ES_F] * kinv)
            # the stack's mean velocity over the step (not its end-point velocity), so that
            # the sliding distance integrates to exactly Δx − Δy
            v_rel = (S[S_X] - x_old) * 1e-6 / dt - S[eo + ES_V]
            force = _friction_force(P, fo, S, eo, v_rel)
            S[eo + ES_F] = force
            S[eo + ES_V] += force * inv_m * dt
            y_prev = S[eo + ES_Y]
            S[eo + ES_Y] += S[eo + ES_V] * dt
            count = S[S_COUNT]
            _sense(P, PEA_P, S, PEA_S, x_old, S[S_X], count, noise, uniform, cursor)
            _sense(P, po2, S, so2, y_prev * 1e6, S[eo + ES_Y] * 1e6, count, noise, uniform,
                   cursor)
        out[k, 0] = u
        out[k, 1] = S[PEA_S + SS_MEAS]
        out[k, 2] = S[S_X]
        out[k, 3] = S[S_VA]
        out[k, 4] = S[so2 + SS_MEAS]
        out[k, 5] = S[eo + ES_Y] * 1e6


def foh_second_order(omega: float, zeta: float, dt: float) -> tuple[np.ndarray, ...]:
    """Exact discretisation of x'' = ω²(w − x) − 2ζω x' for an input w that ramps linearly
    over each step (first-order hold); ``omega`` (ω) in rad/s, ``dt`` in s.

    Returns Φ (2, 2), Γ (2,) and R (2,): [x, x']_{k+1} = Φ [x, x']_k + Γ w_k + R (w_{k+1} − w_k).
    Exact for any dt, so a 34 kHz resonance is stable on a 40 kHz grid.
    """
    a = np.zeros((4, 4))
    a[:2, :2] = [[0.0, 1.0], [-omega**2, -2 * zeta * omega]]
    a[1, 2] = omega**2
    a[2, 3] = 1.0 / dt  # w' = (w_{k+1} − w_k) / dt, carried by the fourth state
    m = expm(a * dt)
    return m[:2, :2].copy(), m[:2, 2].copy(), m[:2, 3].copy()


def zoh_second_order(omega: float, zeta: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact discretisation with the input held over each step (zero-order hold): the
    amplifier, whose input is the piecewise-constant command. ``omega`` in rad/s, ``dt`` in
    s; returns Φ (2, 2) and Γ (2,) as `foh_second_order` does."""
    phi, gamma, _ = foh_second_order(omega, zeta, dt)
    return phi, gamma


def zoh_first_order(bandwidth_hz: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """First-order low-pass in the same [x, x'] form (x' unused and kept at zero).

    Parameters
    ----------
    bandwidth_hz : float
        The -3 dB frequency, Hz.
    dt : float
        The step, s.

    Returns
    -------
    phi : ndarray, shape (2, 2)
    gamma : ndarray, shape (2,)
        [x, x']_{k+1} = Φ [x, x']_k + Γ w_k.
    """
    e = math.exp(-2 * math.pi * bandwidth_hz * dt)
    return np.array([[e, 0.0], [0.0, 0.0]]), np.array([1.0 - e, 0.0])


def foh_first_order(bandwidth_hz: float, dt: float) -> tuple[float, float]:
    """s' = ω(x − s) with x ramping over the step: s_{k+1} = s_k + A (x_k − s_k) + R (x_{k+1} − x_k).

    Parameters
    ----------
    bandwidth_hz : float
        The -3 dB frequency ω / 2π, Hz.
    dt : float
        The step, s.

    Returns
    -------
    A, R : float
        The coefficients above (dimensionless).
    """
    w = 2 * math.pi * bandwidth_hz
    a = -math.expm1(-w * dt)
    return a, 1.0 - a / (w * dt)

