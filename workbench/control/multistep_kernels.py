"""Numba kernels of the delay-robust multi-step NMPC (`000_…`): one network call predicts the
whole horizon (eq. 2), its Jacobian in closed form, and Algorithm 1's Levenberg–Marquardt
iterations on J = hᵀh, h = [f(U) − R; √b ΔU] (eq. 10–17).

Layout of the network's row (`workbench.models.lagged.multistep_config`), base j = k − 1, the
last sample a measurement (fused or not) exists for: displacement lags 0 … na−1 are
ŷ(k−1) … ŷ(k−na) (``yh``); a command of lag L is u(k−1−L): the past ``uh[L]`` for L ≥ 0, the
decision U[−1−L] = u(k−1−L) for L < 0. Outputs: ŷ(k) … ŷ(k+np−1) as increments over ŷ(k−1).
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True)
def forward(W1, b1, W2, b2, t_std, x_mean, x_std, lags, is_y, yh, uh, U, f, Jf):
    """f ← ŷ(k … k+np−1); Jf ← ∂f/∂U (np × nU); returns ∂f[0]/∂ŷ(k−1) (the EKF's g)."""
    H, d = W1.shape
    n_out = W2.shape[0]
    nU = U.size
    x = np.empty(d)
    for m in range(d):
        L = lags[m]
        if is_y[m]:
            v = yh[L]
        elif L >= 0:
            v = uh[L]
        else:
            v = U[min(-1 - L, nU - 1)]
        x[m] = (v - x_mean[m]) / x_std[m]
    a = np.empty(H)
    for h in range(H):
        s = b1[h]
        for m in range(d):
            s += W1[h, m] * x[m]
        a[h] = np.tanh(s)
    for i in range(n_out):
        s = b2[i]
        for h in range(H):
            s += W2[i, h] * a[h]
        f[i] = yh[0] + s * t_std[i]
    Jf[:, :] = 0.0
    g0 = 1.0
    for h in range(H):
        da = 1.0 - a[h] * a[h]
        for m in range(d):
            L = lags[m]
            w = W1[h, m] * da / x_std[m]
            if is_y[m]:
                if L == 0:
                    g0 += W2[0, h] * w * t_std[0]
                continue
            if L >= 0:
                continue
            j = min(-1 - L, nU - 1)
            for i in range(n_out):
                Jf[i, j] += W2[i, h] * w * t_std[i]
    return g0


@numba.njit(cache=True)
def _residual(f, R, U, u_prev, sqrt_b, h):
    n = f.size
    nU = U.size
    for i in range(n):
        h[i] = f[i] - R[i]
    prev = u_prev
    for j in range(nU):
        h[n + j] = sqrt_b * (U[j] - prev)
        prev = U[j]
    s = 0.0
    for i in range(h.size):
        s += h[i] * h[i]
    return s


@numba.njit(cache=True)
def solve(W1, b1, W2, b2, t_std, x_mean, x_std, lags, is_y, yh, uh, U, R, u_prev, sqrt_b,
          tau, lo, hi, max_iter, eps, out):
    """Algorithm 1 on U in place. ``out`` ← [J before, J after, iterations, λ]."""
    n = W2.shape[0]
    nU = U.size
    f = np.empty(n)
    Jf = np.empty((n, nU))
    hvec = np.empty(n + nU)
    G = np.zeros((n + nU, nU))
    for j in range(nU):  # the ΔU rows of G are constant
        G[n + j, j] = sqrt_b
        if j > 0:
            G[n + j, j - 1] = -sqrt_b
    forward(W1, b1, W2, b2, t_std, x_mean, x_std, lags, is_y, yh, uh, U, f, Jf)
    J = _residual(f, R, U, u_prev, sqrt_b, hvec)
    out[0] = J
    lam = -1.0
    it = 0
    trial = np.empty(nU)
    f2 = np.empty(n)
    Jf2 = np.empty((n, nU))
    h2 = np.empty(n + nU)
    while it < max_iter:
        G[:n, :] = Jf
        A = G.T @ G
        g = G.T @ hvec
        if lam < 0.0:  # λ0 = τ·max diag(GᵀG)
            lam = tau * max(np.max(np.diag(A)), 1e-300)
        it += 1
        step = -np.linalg.solve(A + lam * np.eye(nU), g)
        norm = 0.0
        for j in range(nU):
            trial[j] = min(hi, max(lo, U[j] + step[j]))  # clip to the command range
            norm += (trial[j] - U[j]) ** 2
        if norm == 0.0:
            break
        forward(W1, b1, W2, b2, t_std, x_mean, x_std, lags, is_y, yh, uh, trial, f2, Jf2)
        J2 = _residual(f2, R, trial, u_prev, sqrt_b, h2)
        m = trial - U
        predicted = J - np.sum((hvec + G @ m) ** 2)  # ΔL of the Gauss–Newton model
        ratio = (J - J2) / predicted if predicted > 0.0 else -1.0
        if ratio > 0.0:
            U[:] = trial
            f[:] = f2
            Jf[:, :] = Jf2
            hvec[:] = h2
            J = J2
        if ratio < 0.25:
            lam *= 2.0
        elif ratio > 0.75:
            lam /= 3.0
        err = 0.0
        for i in range(n):
            err += (f[i] - R[i]) ** 2
        if err < eps:
            break
    out[1] = J
    out[2] = it
    out[3] = lam


@numba.njit(cache=True)
def shift_in(a, value):
    """a ← [value, a[0], …, a[n−2]]: the newest sample first."""
    for i in range(a.size - 1, 0, -1):
        a[i] = a[i - 1]
    a[0] = value


@numba.njit(cache=True)
def plan(W1, b1, W2, b2, t_std, x_mean, x_std, lags, is_y, yh, uh, U, R, r0, r1, interpolate,
         sqrt_b, tau, lo, hi, max_iter, eps, out):
    """One period's decision: eq. 9's reference, then Algorithm 1 from the warm start in ``U``
    (the caller's shifted previous plan, with MFNN2's u(k) first when it has one). ``R`` holds
    the true preview when not ``interpolate``."""
    n = U.size
    if interpolate:
        step = 2.0 * (r1 - r0) / (n - 1) if n > 1 else 0.0
        for i in range(n):
            R[i] = r0 + step * i
    solve(W1, b1, W2, b2, t_std, x_mean, x_std, lags, is_y, yh, uh, U, R, uh[0], sqrt_b, tau,
          lo, hi, max_iter, eps, out)
