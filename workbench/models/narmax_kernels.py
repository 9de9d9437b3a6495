"""Numba kernels of the NARMAX MLP: free-run simulation with its parameter Jacobian.

One tanh hidden layer and a linear output (`001_…` eq. 3–6; `004_…` eq. 2):
``net(x) = W2·tanh(W1 x + b1) + b2``. The prediction of the creep-free output is
``y_nc(k) = skip·y_nc(k−1) + s·[net(x(k)) − eq·net(x_rest(k))]`` where ``x`` holds the output
lags (``A`` applied to past predictions) and the exogenous columns, and ``x_rest`` keeps only
the static columns. An output creep bank adds PI's log law as first-order stages:
``z_i(k) = a_i z_i(k−1) + (1 − a_i) y_nc(k)``, ``y(k) = y_nc(k) + Σ c_i z_i(k)``.

Parameters θ = [W1 (H·D, row-major), b1 (H), W2 (H), b2, c (n_creep)]. The Jacobian dŷ/dθ is
propagated forward through the recursion (dynamic backpropagation): what Levenberg–Marquardt
needs for simulation-error (output-error) training.
"""

from __future__ import annotations

import numba
import numpy as np

from workbench.models.zeroing import zero1, zero2


@numba.njit(cache=True)
def _net(theta, H, D, x, h, g):
    """net(x); fills h = tanh(·) and g = W2 ⊙ (1 − h²)."""
    out = theta[H * D + 2 * H]
    for j in range(H):
        a = theta[H * D + j]
        for m in range(D):
            a += theta[j * D + m] * x[m]
        h[j] = np.tanh(a)
        w2 = theta[H * D + H + j]
        g[j] = w2 * (1.0 - h[j] * h[j])
        out += w2 * h[j]
    return out


@numba.njit(cache=True, inline="always")
def _forward(theta, H, D, na, A, skip, eq, static, oscale, ca, hist, z, x, xr, h, g, hr, gr):
    """One sample of the recursion (`001_…` eq. 3–6 with the creep bank): ``x[na:]`` holds the
    exogenous columns; fills ``x[:na]`` from the lags, h, g (and hr, gr at the rest point),
    updates the creep states ``z``; returns (y_nc, y), normalised. The lags are shifted by the
    caller, after it has used them (`simulate` differentiates through them first)."""
    nc = ca.size
    pm = theta.size - nc
    for i in range(na):
        v = 0.0
        for q in range(na):
            v += A[i, q] * hist[q]
        x[i] = v
    out = _net(theta, H, D, x, h, g)
    if eq:
        for m in static:
            xr[m] = x[m]
        out -= _net(theta, H, D, xr, hr, gr)
    ync = oscale * out + (skip * hist[0] if na > 0 else 0.0)
    yk = ync
    for q in range(nc):
        z[q] = ca[q] * z[q] + (1.0 - ca[q]) * ync
        yk += theta[pm + q] * z[q]
    return ync, yk


@numba.njit(cache=True)
def simulate(theta, H, D, na, A, skip, eq, static, oscale, ca, X, Yinit, Zinit, starts, L,
             want_jac, yhat, J):
    """Free-run over windows ``starts[w] + na … starts[w] + L − 1``.

    Shapes: X (n, D − na) exogenous columns; Yinit (n,) normalised outputs used as the
    window's initial history (its first na samples, creep-free: Y − Σ c z); Zinit (n, nc)
    creep states for those samples; yhat (rows,); J (rows, P) filled when ``want_jac``.
    """
    nc = ca.size
    P = theta.size
    pm = P - nc
    x = np.empty(D)
    xr = np.zeros(D)
    h = np.empty(H)
    g = np.empty(H)
    hr = np.zeros(H)
    gr = np.zeros(H)
    S = np.zeros((na, P))
    SZ = np.zeros((nc, P))
    s = np.empty(P)
    hist = np.empty(na)
    z = np.empty(nc)
    row = 0
    for w in range(starts.size):
        s0 = starts[w]
        for i in range(na):
            k0 = s0 + na - 1 - i
            v = Yinit[k0]
            for q in range(nc):
                v -= theta[pm + q] * Zinit[k0, q]
            hist[i] = v
        for q in range(nc):
            z[q] = Zinit[s0 + na - 1, q]
        zero2(S, S.shape[0])
        zero2(SZ, SZ.shape[0])
        for i in range(na):  # the initial history y − Σ c z depends on the creep gains
            for q in range(nc):
                S[i, pm + q] = -Zinit[s0 + na - 1 - i, q]
        for k in range(s0 + na, s0 + L):
            for m in range(D - na):
                x[na + m] = X[k, m]
            ync, yk = _forward(theta, H, D, na, A, skip, eq, static, oscale, ca, hist, z, x, xr,
                               h, g, hr, gr)
            yhat[row] = yk
            if want_jac:
                zero1(s, s.size)
                for j in range(H):
                    for m in range(D):
                        s[j * D + m] = oscale * g[j] * x[m]
                    s[H * D + j] = oscale * g[j]
                    s[H * D + H + j] = oscale * h[j]
                s[H * D + 2 * H] = oscale
                if eq:
                    for j in range(H):
                        for m in static:
                            s[j * D + m] -= oscale * gr[j] * xr[m]
                        s[H * D + j] -= oscale * gr[j]
                        s[H * D + H + j] -= oscale * hr[j]
                    s[H * D + 2 * H] = 0.0
                if na > 0:
                    for p in range(P):
                        s[p] += skip * S[0, p]
                for i in range(na):
                    dfdx = 0.0
                    for j in range(H):
                        dfdx += g[j] * theta[j * D + i]
                    if eq and i == 0 and static.size and static[0] == 0:
                        for j in range(H):
                            dfdx -= gr[j] * theta[j * D]
                    dfdx *= oscale
                    for q in range(na):
                        c = dfdx * A[i, q]
                        if c != 0.0:
                            for p in range(P):
                                s[p] += c * S[q, p]
                for p in range(P):
                    J[row, p] = s[p]
                for q in range(nc):
                    for p in range(P):
                        SZ[q, p] = ca[q] * SZ[q, p] + (1.0 - ca[q]) * s[p]
                        J[row, p] += theta[pm + q] * SZ[q, p]
                    J[row, pm + q] += z[q]
                for i in range(na - 1, 0, -1):
                    S[i, :] = S[i - 1, :]
                if na > 0:
                    S[0, :] = s
            for i in range(na - 1, 0, -1):
                hist[i] = hist[i - 1]
            if na > 0:
                hist[0] = ync
            row += 1
    return row


@numba.njit(cache=True)
def creep_states(Y, c, ca, start):
    """Creep states behind a measured output: invert y = y_nc + Σ c z exactly. ``start[q]``
    is the output level stage q is settled at when the record begins (the rest value for a
    record that starts at rest; a local mean for one cut from mid-stream).
    Shape: Y (n,) -> (n, nc)."""
    n, nc = Y.size, ca.size
    Z = np.empty((n, nc))
    z = np.empty(nc)
    den, total = 1.0, 1.0
    for q in range(nc):
        den += c[q] * (1.0 - ca[q])
        total += c[q]
    for q in range(nc):
        z[q] = start[q] / total
    for k in range(n):
        acc = Y[k]
        for q in range(nc):
            acc -= c[q] * ca[q] * z[q]
        ync = acc / den
        for q in range(nc):
            z[q] = ca[q] * z[q] + (1.0 - ca[q]) * ync
            Z[k, q] = z[q]
    return Z


def creep_start(Y, taus_samples, at_rest: bool):
    """Where each creep stage starts: at the first sample for a record that begins at rest,
    else at the mean over the stage's own time constant (the best guess mid-stream).
    Shape: Y (n,) normalised outputs, ``taus_samples`` (nc,) time constants in samples
    -> (nc,) normalised output levels (`creep_states`' ``start``)."""
    if at_rest or Y.size == 0:
        return np.full(len(taus_samples), Y[0] if Y.size else 0.0)
    return np.array([Y[:max(1, min(Y.size, int(t)))].mean() for t in taus_samples])


@numba.njit(cache=True)
def step(theta, H, D, na, A, skip, eq, static, oscale, ca, x_exo, hist, z, x, xr, h, g, hr, gr):
    """One prediction from a state, as `simulate` makes it (the same `_forward`): updates
    ``hist`` (creep-free outputs, newest first) and ``z`` in place and returns the normalised
    y(k). Scratch: x, xr (D; xr zero at first), h, g, hr, gr (H). For the ONNX export's check."""
    for m in range(D - na):
        x[na + m] = x_exo[m]
    ync, y = _forward(theta, H, D, na, A, skip, eq, static, oscale, ca, hist, z, x, xr, h, g,
                      hr, gr)
    for i in range(na - 1, 0, -1):
        hist[i] = hist[i - 1]
    if na > 0:
        hist[0] = ync
    return y
