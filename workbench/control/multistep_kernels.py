"""Numba kernels of the delay-robust multi-step NMPC (`000_…`): one network call predicts the
whole horizon (eq. 2), its Jacobian in closed form, and Algorithm 1's Levenberg–Marquardt
iterations on J = hᵀh, h = [f(U) − R; √b ΔU] (eq. 10–17).

Layout of the network's window (`workbench.models.lagged.multistep_config`), base j = k − 1,
the last sample a reading (fused or not) exists for: displacement lags 0 … na−1 are
ŷ(k−1) … ŷ(k−na) (``yh``); a command of lag L is u(k−1−L): the past ``uh[L]`` for L ≥ 0, the
decision ``U[−1−L]`` = u(k−1−L) for L < 0. The features are signed differences of window values,
some in absolute value (`workbench.models.lagged.FeatureMap`: ``pos``, ``neg``, ``absolute``,
``static``); with ``equilibrium`` the output is net(x) − net(x_rest). Outputs: ŷ(k) …
ŷ(k+np−1) as increments over ŷ(k−1); with a reading latency of nk samples the first nk of them
are fixed by commands already applied (the stage's position now) and the last np − nk are
what the decisions U = [u(k) … u(k+np−nk−1)] move.

``net`` below is `LaggedModel.kernel_net()`'s tuple, unpacked.
"""

from __future__ import annotations

import numba
import numpy as np

# the NMPC-LM's own factorisation (Algorithm 2 tests positive definiteness with it), shared
from workbench.control.nmpc_kernels import _chol_solve as chol_solve, _cholesky as cholesky


@numba.njit(cache=True)
def forward(W1, b1, W2, b2, t_std, x_mean, x_std, lags, is_y, pos, neg, absolute, static,
            equilibrium, yh, uh, U, f, Jf):
    """f ← ŷ(k … k+np−1) [µm]; Jf ← ∂f/∂U (np × nU) [µm/V], exact (the subgradient 0 at a
    vanishing increment's |Δu|); returns g = ∂f[0]/∂ŷ(k−1), the EKF's state gain."""
    H, d = W1.shape
    n_out = W2.shape[0]
    nt = lags.size
    raw = np.empty(nt)
    for t in range(nt):
        L = lags[t]
        raw[t] = yh[L] if is_y[t] else (uh[L] if L >= 0 else U[-1 - L])
    x = np.empty(d)
    xs = np.empty(d)
    slope = np.empty(d)  # ∂x[m]/∂raw[pos[m]]; ∂x[m]/∂raw[neg[m]] is its negative
    for m in range(d):
        v = raw[pos[m]]
        if neg[m] >= 0:
            v -= raw[neg[m]]
        s = 1.0
        if absolute[m]:
            s = 1.0 if v > 0.0 else (-1.0 if v < 0.0 else 0.0)
            v = abs(v)
        x[m] = (v - x_mean[m]) / x_std[m]
        xs[m] = x[m] if static[m] else -x_mean[m] / x_std[m]
        slope[m] = s / x_std[m]
    a = np.empty(H)
    da = np.empty(H)
    das = np.empty(H)
    for h in range(H):
        z = b1[h]
        zs = b1[h]
        for m in range(d):
            z += W1[h, m] * x[m]
            zs += W1[h, m] * xs[m]
        a[h] = np.tanh(z)
        da[h] = 1.0 - a[h] * a[h]
        ar = np.tanh(zs)
        das[h] = 1.0 - ar * ar if equilibrium else 0.0
        if equilibrium:
            a[h] -= ar
    for i in range(n_out):
        s = 0.0 if equilibrium else b2[i]
        for h in range(H):
            s += W2[i, h] * a[h]
        f[i] = yh[0] + s * t_std[i]
    for i in range(n_out):
        for j in range(Jf.shape[1]):
            Jf[i, j] = 0.0
    g = 1.0
    for h in range(H):
        for m in range(d):
            for side in range(2):
                t = pos[m] if side == 0 else neg[m]
                if t < 0:
                    continue
                c = W1[h, m] * (slope[m] if side == 0 else -slope[m])
                L = lags[t]
                if is_y[t]:
                    if L == 0:
                        g += W2[0, h] * t_std[0] * c * (da[h] - (das[h] if static[m] else 0.0))
                elif L < 0:
                    j = -1 - L
                    for i in range(n_out):
                        Jf[i, j] += W2[i, h] * da[h] * c * t_std[i]
    return g


@numba.njit(cache=True)
def _residual(f, first, R, U, u_prev, sqrt_b, h):
    """h ← [f[first:] − R; √b ΔU] with ΔU's last entry u(k) − u(k−1) (eq. 11); returns hᵀh."""
    n = f.size - first
    nU = U.size
    for i in range(n):
        h[i] = f[first + i] - R[i]
    prev = u_prev
    for j in range(nU):
        h[n + j] = sqrt_b * (U[j] - prev)
        prev = U[j]
    s = 0.0
    for i in range(h.size):
        s += h[i] * h[i]
    return s


@numba.njit(cache=True)
def _normal_equations(G, h, A, grad):
    """A ← GᵀG, grad ← −Gᵀh (Algorithm 1's system; G (rows, nU), h (rows,))."""
    rows, nU = G.shape
    for a in range(nU):
        for b in range(nU):
            v = 0.0
            for i in range(rows):
                v += G[i, a] * G[i, b]
            A[a, b] = v
        v = 0.0
        for i in range(rows):
            v += G[i, a] * h[i]
        grad[a] = -v


@numba.njit(cache=True)
def _linearised_cost(G, h, trial, U):
    """‖h + G m‖², m = trial − U: the Gauss–Newton model's J at the step."""
    rows, nU = G.shape
    total = 0.0
    for i in range(rows):
        v = h[i]
        for j in range(nU):
            v += G[i, j] * (trial[j] - U[j])
        total += v * v
    return total


@numba.njit(cache=True)
def solve(W1, b1, W2, b2, t_std, x_mean, x_std, lags, is_y, pos, neg, absolute, static,
          equilibrium, yh, uh, U, R, first, u_prev, sqrt_b, tau, lo, hi, max_iter, eps, out):
    """Algorithm 1 on U in place, on the outputs ``first`` … np−1 against R. ``out`` ← [J
    before, J after, iterations, λ]. The step solves (GᵀG + λI) m = −Gᵀh by Cholesky; where
    rounding defeats it (λ tiny against a singular GᵀG) λ is doubled until it succeeds."""
    n_all = W2.shape[0]
    n = n_all - first
    nU = U.size
    rows = n + nU
    f = np.empty(n_all)
    Jf = np.empty((n_all, nU))
    hvec = np.empty(rows)
    G = np.zeros((rows, nU))
    for j in range(nU):  # the ΔU rows of G are constant
        G[n + j, j] = sqrt_b
        if j > 0:
            G[n + j, j - 1] = -sqrt_b
    forward(W1, b1, W2, b2, t_std, x_mean, x_std, lags, is_y, pos, neg, absolute, static,
            equilibrium, yh, uh, U, f, Jf)
    J = _residual(f, first, R, U, u_prev, sqrt_b, hvec)
    out[0] = J
    lam = -1.0
    it = 0
    trial = np.empty(nU)
    f2 = np.empty(n_all)
    Jf2 = np.empty((n_all, nU))
    h2 = np.empty(rows)
    A = np.empty((nU, nU))
    M = np.empty((nU, nU))
    L = np.zeros((nU, nU))
    grad = np.empty(nU)
    step = np.empty(nU)
    while it < max_iter:
        for i in range(n):
            for j in range(nU):
                G[i, j] = Jf[first + i, j]
        _normal_equations(G, hvec, A, grad)
        if lam < 0.0:  # λ0 = τ·max diag(GᵀG)
            top = A[0, 0]
            for a in range(1, nU):
                top = max(top, A[a, a])
            lam = tau * max(top, 1e-300)
        it += 1
        while True:
            for a in range(nU):
                for b in range(nU):
                    M[a, b] = A[a, b] + (lam if a == b else 0.0)
            if cholesky(M, L) or not lam < 1e300:
                break
            lam *= 2.0
        chol_solve(L, grad, step)  # m = −(GᵀG + λI)⁻¹ Gᵀh
        norm = 0.0
        for j in range(nU):
            trial[j] = min(hi, max(lo, U[j] + step[j]))  # clip to the command range
            d = trial[j] - U[j]
            norm += d * d
        if not norm > 0.0:  # no move, or a step that is not a number
            break
        forward(W1, b1, W2, b2, t_std, x_mean, x_std, lags, is_y, pos, neg, absolute, static,
                equilibrium, yh, uh, trial, f2, Jf2)
        J2 = _residual(f2, first, R, trial, u_prev, sqrt_b, h2)
        predicted = J - _linearised_cost(G, hvec, trial, U)  # ΔL (eq. 17)
        ratio = (J - J2) / predicted if predicted > 0.0 else -1.0  # eq. 16
        if J2 < J:  # accepted: the trial point's arrays become the current ones
            for j in range(nU):
                U[j] = trial[j]
            f, f2 = f2, f
            Jf, Jf2 = Jf2, Jf
            hvec, h2 = h2, hvec
            J = J2
        if ratio < 0.25:
            lam *= 2.0
        elif ratio > 0.75:
            lam /= 3.0
        err = 0.0
        for i in range(n):
            e = f[first + i] - R[i]
            err += e * e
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
def interpolated_reference(r0, r1, n_horizon, R):
    """Eq. 9: R_i = r(k) + i·2(r(k+1) − r(k))/(np − 1), i = 0 … len(R)−1 (the line from r(k)
    through r(k+1), reaching 2r(k+1) − r(k) at the paper's np − 1)."""
    step = 2.0 * (r1 - r0) / (n_horizon - 1) if n_horizon > 1 else 0.0
    for i in range(R.size):
        R[i] = r0 + step * i
