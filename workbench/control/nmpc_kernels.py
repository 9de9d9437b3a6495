"""Numba kernels of the NMPC-LM controller (`001_…` §III): Algorithm 2 and one control period.

Decision variables U = [Δu(k) … Δu(k+Nu−1)] (eq. 11); after the control horizon the command
is held. The predictor (eq. 12) starts from a state — creep-free output lags ``hist`` and
creep states ``z``, both normalised, kept from the measurements, their filtered estimate or the
model's own run (`control_step`) — and runs the model's own recursion over N2 samples
(`workbench.models.narmax_runtime.predict`, the models' runtime: control never sees the
parameter layout). Forward-mode differentiation through that recursion gives dŷ/dU and d²ŷ/dU²,
hence the true Hessian of eq. 13: H = 2 Σ (∇ŷ ∇ŷᵀ − e ∇²ŷ) + 2ρ I, which need not be
positive definite — the reason Algorithm 2 tests a Cholesky factorisation and raises λ
four-fold when it fails.

The criterion is evaluated in the model's normalised coordinates (see `nmpc.py`):
``J = Σ_{j=N1..N2} ((r − ŷ)/y_std)² + ρ Σ (Δu/u_std)²``.
"""

from __future__ import annotations

import numba
import numpy as np

from workbench.control.aim import shift_preview
from workbench.control.nmpc_filter import ALPHA, DISTURBANCE, MODE, POLE, PREDICTED, update
from workbench.models.narmax_runtime import invert_creep, predict, workspace


@numba.njit(cache=True)
def _cholesky(M, L):
    """L Lᵀ = M; False when M is not positive definite (Algorithm 2, step 2)."""
    n = M.shape[0]
    for i in range(n):
        for j in range(i + 1):
            s = M[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            if i == j:
                if not s > 0.0:
                    return False
                L[i, i] = np.sqrt(s)
            else:
                L[i, j] = s / L[j, j]
    return True


@numba.njit(cache=True)
def _chol_solve(L, b, out):
    n = b.size
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= L[i, k] * out[k]
        out[i] = s / L[i, i]
    for i in range(n - 1, -1, -1):
        s = out[i]
        for k in range(i + 1, n):
            s -= L[k, i] * out[k]
        out[i] = s / L[i, i]


@numba.njit(cache=True)
def _cost(R, yhat, U, n1, rho_n, u_std):
    J = 0.0
    for j in range(n1, R.size):
        e = R[j] - yhat[j]
        J += e * e
    for l in range(U.size):
        v = U[l] / u_std
        J += rho_n * v * v
    return J


def pack(state, n1: int, max_iter: int, rho: float, eps: float, lam_max: float):
    """The scalar arguments of `solve` as two arrays (numba dispatch is per argument)."""
    s = state.s
    ints = np.array([state.H, state.D, state.na, int(state.eq), state.form, state.nk, state.nb,
                     n1, max_iter], dtype=np.int64)
    floats = np.array([state.skip, state.oscale, s.u_mean, s.u_std, s.du_std, rho, eps,
                       lam_max], dtype=np.float64)
    return ints, floats


@numba.njit(cache=True)
def solve(theta, Wh, ca, ints, floats, hist0, z0, upast, R, U, yhat, out):
    """Algorithm 2 of `001_…`: Levenberg–Marquardt on J(U) with the true Hessian.

    ``R`` (N2,) normalised reference; predictions before index n1 (= N1 − 1) are not
    penalised. ``U`` (Nu,) is the warm start and is overwritten with the solution; ``yhat``
    receives the prediction at it. ``out`` = [J, iterations, λ, Cholesky failures, accepted
    steps]; λ is read from ``out[2]`` on entry (it carries over between control steps).
    """
    H, D, na, eq, form, nk, nb, n1, max_iter = ints
    skip, oscale, u_mean, u_std, du_std, rho, eps, lam_max = floats
    eq = eq != 0
    lam = out[2]
    N2, Nu = R.size, U.size
    dY = np.empty((N2, Nu))
    d2Y = np.empty((N2, Nu, Nu))
    dYt = np.empty((N2, Nu))
    d2Yt = np.empty((N2, Nu, Nu))
    Hm = np.empty((Nu, Nu))
    G = np.empty(Nu)
    L = np.zeros((Nu, Nu))
    M = np.empty((Nu, Nu))
    mu = np.empty(Nu)
    Ut = np.empty(Nu)
    yt = np.empty(N2)
    scale = u_std * u_std
    work = workspace(na, ca.size, D, Nu, N2, upast.size)
    predict(theta, H, D, na, Wh, skip, eq, oscale, ca, form, nk, nb, u_mean, u_std, du_std,
            hist0, z0, upast, U, N2, 2 if max_iter > 0 else 0, yhat, dY, d2Y, work)
    J = _cost(R, yhat, U, n1, rho, u_std)
    fails = 0
    accepted = 0
    it = 0
    need = True
    while it < max_iter:
        if need:  # gradient and true Hessian at U (eq. 13)
            for l in range(Nu):
                G[l] = 2.0 * rho * U[l] / scale
                for m in range(Nu):
                    Hm[l, m] = 2.0 * rho / scale if l == m else 0.0
            for j in range(n1, N2):
                e = R[j] - yhat[j]
                for l in range(Nu):
                    G[l] -= 2.0 * e * dY[j, l]
                    for m in range(Nu):
                        Hm[l, m] += 2.0 * (dY[j, l] * dY[j, m] - e * d2Y[j, l, m])
            need = False
        while True:  # step 2: Cholesky of H + λI, λ ← 4λ until it succeeds
            for l in range(Nu):
                for m in range(Nu):
                    M[l, m] = Hm[l, m] + (lam if l == m else 0.0)
            if _cholesky(M, L):
                break
            fails += 1
            lam *= 4.0
            if lam > lam_max:
                break
        if lam > lam_max:
            break
        for l in range(Nu):
            Ut[l] = -G[l]
        _chol_solve(L, Ut, mu)  # step 3
        for l in range(Nu):
            Ut[l] = U[l] + mu[l]
        # the trial point, with derivatives when another iteration may follow: most trials
        # are accepted, and then they need not be recomputed
        more = 2 if it + 1 < max_iter else 0
        predict(theta, H, D, na, Wh, skip, eq, oscale, ca, form, nk, nb, u_mean, u_std, du_std,
                hist0, z0, upast, Ut, N2, more, yt, dYt, d2Yt, work)
        Jt = _cost(R, yt, Ut, n1, rho, u_std)  # step 4: gain ratio
        mm, mg = 0.0, 0.0
        for l in range(Nu):
            mm += mu[l] * mu[l]
            mg += mu[l] * G[l]
        den = lam * mm - mg
        ratio = 2.0 * (J - Jt) / den if den > 0.0 else -1.0
        if ratio < 0.25:  # steps 5–6
            lam *= 2.0
        elif ratio > 0.75:
            lam *= 0.5
        it += 1
        change = abs(J - Jt)
        if Jt < J:  # step 7
            for l in range(Nu):
                U[l] = Ut[l]
            accepted += 1
            J = Jt
            for j in range(N2):
                yhat[j] = yt[j]
            if more:
                dY, dYt = dYt, dY
                d2Y, d2Yt = d2Yt, d2Y
                need = True
        if change < eps * J:  # step 8, relative: J's scale follows ρ and the units
            break
    out[0] = J
    out[1] = it
    out[2] = lam
    out[3] = fails
    out[4] = accepted


@numba.njit(cache=True)
def control_step(theta, Wh, ca, creep, ints, floats, sf, hist, z, upast, reference, past, aim_f,
                 R, U, yhat, out, measurement, u_prev, dist, internals):
    """One NMPC period in one call: take in y(k−1) (`invert_creep`), aim the preview at the
    stage (`shift_preview`, when ``past`` is not empty), solve, clamp u(k) to the command range
    and slew limit, shift the plan and the command history, and write the period's internals.
    Returns u(k). ``sf`` = [y_mean, y_std, den = 1 + Σ c(1 − a), lo, hi, slew per step].
    ``internals`` (8 + N2,) ← [J, iterations, λ, Cholesky failures, ŷ(k), ŷ(k+N2−1),
    disturbance, filter gain, ŷ(k) … ŷ(k+N2−1)], outputs in um: `nmpc.CHANNELS` and the
    horizon's, in their order.

    ``dist`` is the state vector `nmpc_filter.state_vector` builds. Mode 0: the predictor starts
    from the measured state (eq. 12 as printed). Mode 1: from the model's own state, run on the
    applied commands, with the output disturbance d = y − ŷ (first-order filtered, pole α) added
    over the horizon — the independent-model form, in which unmodelled fast dynamics (a
    payload's resonance) reach the plan only through d instead of through every lag of the
    regressor. Mode 2: from a filtered state (`nmpc_filter.update`), so that the sensor noise is
    not fed back through the lags."""
    y_mean, y_std, den, lo, hi, slew = sf[0], sf[1], sf[2], sf[3], sf[4], sf[5]
    nc = z.size
    yn = (measurement - y_mean) / y_std
    d = 0.0
    if dist[MODE] == 1.0:
        d = dist[POLE] * dist[DISTURBANCE] + (1.0 - dist[POLE]) * (yn - dist[PREDICTED])
        dist[DISTURBANCE] = d
        yn = dist[PREDICTED]
    elif dist[MODE] == 2.0:
        yn = update(dist, yn)
        d = dist[DISTURBANCE]
    invert_creep(yn, creep, ca, den, hist, z)
    if past.size:
        shift_preview(reference, past, aim_f, R)
        for j in range(R.size):
            R[j] = (R[j] - y_mean) / y_std - d
    else:
        for j in range(R.size):
            R[j] = (reference[j] - y_mean) / y_std - d
    solve(theta, Wh, ca, ints, floats, hist, z, upast, R, U, yhat, out)
    du = U[0]
    if not np.isfinite(du):  # a failed solve holds the command and starts afresh
        U[:] = 0.0
        du = 0.0
    u = u_prev + du
    if u - u_prev > slew:
        u = u_prev + slew
    elif u_prev - u > slew:
        u = u_prev - slew
    u = min(hi, max(lo, u))
    if dist[MODE] > 0.0:  # the model's ŷ(k) under the command actually applied
        if u == u_prev + du:  # as planned: ŷ(k) depends on Δu(k) alone, the solve has it
            dist[PREDICTED] = yhat[0]
        else:  # clamped: predict it again for the applied Δu
            H, D, na_, eq, form, nk, nb = ints[0], ints[1], ints[2], ints[3], ints[4], ints[5], \
                ints[6]
            y1 = np.empty(1)
            predict(theta, H, D, na_, Wh, floats[0], eq != 0, floats[1], ca, form, nk, nb,
                    floats[2], floats[3], floats[4], hist, z, upast, np.array([u - u_prev]), 1,
                    0, y1, np.empty((1, 1)), np.empty((1, 1, 1)),
                    workspace(na_, nc, D, 1, 1, upast.size))
            dist[PREDICTED] = y1[0]
    for l in range(U.size - 1):  # warm start: the rest of this plan, one period on
        U[l] = U[l + 1]
    for i in range(upast.size - 1, 0, -1):
        upast[i] = upast[i - 1]
    upast[0] = u
    n2 = yhat.size
    for q in range(4):
        internals[q] = out[q]
    for j in range(n2):
        internals[8 + j] = yhat[j] * y_std + y_mean
    internals[4], internals[5] = internals[8], internals[8 + n2 - 1]
    internals[6] = dist[DISTURBANCE] * y_std
    internals[7] = dist[ALPHA]
    return u
