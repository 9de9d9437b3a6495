"""The torch-free NARMAX runtime a controller and a twin step: the measured state and the
prediction over a horizon with its exact derivatives in the coming command increments.

`workbench.models.narmax_kernels.simulate` is the same recursion over a whole record, with the
Jacobian in the parameters θ that fitting needs; `predict` here runs it from a state over N2
samples with the derivatives in the decision variables U = [Δu(k) … Δu(k+Nu−1)] that the NMPC
needs (`001_…` eq. 12–13). The two differentiate in different variables and are kept apart for
speed (the lags folded into the hidden layer, a tanh 4× faster than libm's); the tests hold
their values equal to 1e-12. `invert_creep` is the one place the output creep bank is inverted
for a measured sample (`creep_states` runs it over a record).

Shapes: ``hist`` (na,) creep-free output lags, newest first; ``z`` (nc,) creep states; both in
the model's normalised output units. ``upast`` (nk + nb + 2,) the last commands [V], newest
first.
"""

from __future__ import annotations

import numba
import numpy as np

from workbench.errors import ConfigError
from workbench.models.zeroing import zero1, zero2, zero3

PAPER, INCREMENT, HYSTERETIC = 0, 1, 2
FORMS = {"paper": PAPER, "increment": INCREMENT, "hysteretic": HYSTERETIC}


@numba.njit(cache=True)
def creep_free(yn, creep, ca, den, z):
    """y_nc from a (normalised) output y = y_nc + Σ c_i z_i(k), z_i(k) = a_i z_i(k−1) + (1 − a_i)
    y_nc, given the creep states ``z`` = z(k−1) before it; ``den`` = 1 + Σ c_i (1 − a_i)."""
    acc = yn
    for q in range(z.size):
        acc -= creep[q] * ca[q] * z[q]
    return acc / den


@numba.njit(cache=True)
def invert_creep(yn, creep, ca, den, hist, z):
    """Take in a measured (normalised) output: its y_nc (`creep_free`), then ``z`` updated and
    ``hist`` shifted in place. Returns y_nc."""
    nc, na = z.size, hist.size
    ync = creep_free(yn, creep, ca, den, z)
    for q in range(nc):
        z[q] = ca[q] * z[q] + (1.0 - ca[q]) * ync
    for i in range(na - 1, 0, -1):
        hist[i] = hist[i - 1]
    if na > 0:
        hist[0] = ync
    return ync


@numba.njit(cache=True)
def _du_at(i, l, Nu):
    """∂u(k+i)/∂Δu(k+l): future commands integrate U, held after the control horizon."""
    return 1.0 if (i >= 0 and l <= i and l < Nu) else 0.0


@numba.njit(cache=True)
def predict(theta, H, D, na, Wh, skip, eq, oscale, ca, form, nk, nb, u_mean, u_std, du_std,
            hist0, z0, upast, U, N2, want, yhat, dY, d2Y, work):
    """Predict ŷ(k … k+N2−1) (normalised) for the decision vector U.

    ``Wh`` (H, na) = W1[:, :na] @ A: the hidden layer's weights on the creep-free output lags.
    ``upast[m]`` = u(k−1−m). With ``want`` = 1 fill dY (N2, Nu), with ``want`` = 2 also
    d2Y (N2, Nu, Nu). ``work`` comes from `workspace`. Causality keeps it cheap: ŷ(k+j)
    depends on Δu(k+l) for l ≤ j only, and the curvature is symmetric.
    Units: U (Nu,) and ``upast`` in V (``u_mean``, ``u_std``, ``du_std`` normalise them);
    yhat (≥ N2,), dY and d2Y in normalised output units (per V, per V²).
    """
    Nu = U.size
    nc = ca.size
    pm = theta.size - nc
    W2 = H * D + H
    hist, z, dh, d2h, dz, d2z, dx, da, dn, d2n, uf = work
    P = upast.size
    for i in range(P):  # uf[P + i] = u(k+i)
        uf[P - 1 - i] = upast[i]
    v = upast[0]
    for i in range(N2):
        if i < Nu:
            v += U[i]
        uf[P + i] = v
    for i in range(na):
        hist[i] = hist0[i]
    for q in range(nc):
        z[q] = z0[q]
    if want:
        zero2(dh, dh.shape[0])
        zero2(dz, dz.shape[0])
        zero2(dY, N2)
        if want > 1:
            zero3(d2h, d2h.shape[0])
            zero3(d2z, d2z.shape[0])
            zero3(d2Y, N2)
    x = np.empty(D - na)
    vq = np.zeros(max(na, 1))
    for j in range(N2):
        nl = min(j + 1, Nu)  # the decisions that can reach ŷ(k+j)
        # exogenous columns: linear in U except |Δu| (derivative sign, curvature 0)
        if want:
            zero2(dx, dx.shape[0])
        if form == PAPER:
            for m in range(nb + 1):
                i = j - nk - m
                x[m] = (uf[P + i] - u_mean) / u_std
                if want:
                    for l in range(nl):
                        dx[m, l] = _du_at(i, l, Nu) / u_std
        else:
            i = j - nk
            x[0] = (uf[P + i] - u_mean) / u_std
            if want:
                for l in range(nl):
                    dx[0, l] = _du_at(i, l, Nu) / u_std
            for m in range(nb):
                i = j - nk - m
                d = (uf[P + i] - uf[P + i - 1]) / du_std
                x[1 + m] = d
                if form == HYSTERETIC:
                    x[1 + nb + m] = abs(d)
                if want:
                    sg = 1.0 if d >= 0.0 else -1.0
                    for l in range(nl):
                        g = (_du_at(i, l, Nu) - _du_at(i - 1, l, Nu)) / du_std
                        dx[1 + m, l] = g
                        if form == HYSTERETIC:
                            dx[1 + nb + m, l] = sg * g
        # the net with gradient and curvature, minus the same at the rest point (eq)
        out = 0.0
        if want:
            zero1(dn, dn.size)
            if want > 1:
                zero2(d2n, d2n.shape[0])
        for rest in range(2 if eq else 1):
            sign = 1.0 if rest == 0 else -1.0
            acc = theta[W2 + H]
            for hj in range(H):
                a = theta[H * D + hj]
                if rest == 0:
                    for q in range(na):
                        a += Wh[hj, q] * hist[q]
                    for m in range(D - na):
                        a += theta[hj * D + na + m] * x[m]
                else:  # the static columns only: y_nc(k−1) and u(k−nk)
                    a += theta[hj * D] * hist[0] + theta[hj * D + na] * x[0]
                t = 1.0 - 2.0 / (np.exp(2.0 * a) + 1.0)  # tanh, 4× faster than libm's
                w = theta[W2 + hj]
                acc += w * t
                if want:
                    t1 = sign * w * (1.0 - t * t)
                    t2 = -2.0 * t * t1
                    if rest == 0:
                        w = Wh[hj, 0] if na > 0 else 0.0
                        for l in range(nl):
                            da[l] = w * dh[0, l] if na > 0 else 0.0
                        for q in range(1, na):
                            w = Wh[hj, q]
                            for l in range(nl):
                                da[l] += w * dh[q, l]
                        for m in range(D - na):
                            w = theta[hj * D + na + m]
                            for l in range(nl):
                                da[l] += w * dx[m, l]
                    else:
                        w, w2 = theta[hj * D], theta[hj * D + na]
                        for l in range(nl):
                            da[l] = w * dh[0, l] + w2 * dx[0, l]
                    for l in range(nl):
                        dn[l] += t1 * da[l]
                    if want > 1:
                        for l in range(nl):
                            for m2 in range(l + 1):
                                d2n[l, m2] += t2 * da[l] * da[m2]
                        # the curvature of the lags enters linearly: Σ_h t1_h W_hq, once
                        if rest == 0:
                            for q in range(na):
                                vq[q] += t1 * Wh[hj, q]
                        else:
                            vq[0] += t1 * theta[hj * D]
            if want > 1:
                for q in range(na if rest == 0 else 1):
                    v = vq[q]
                    vq[q] = 0.0
                    for l in range(nl):
                        for m2 in range(l + 1):
                            d2n[l, m2] += v * d2h[q, l, m2]
            out += sign * acc
        ync = oscale * out + (skip * hist[0] if na > 0 else 0.0)
        y = ync
        for q in range(nc):
            z[q] = ca[q] * z[q] + (1.0 - ca[q]) * ync
            y += theta[pm + q] * z[q]
        yhat[j] = y
        # dn, d2n become the derivatives of y_nc(k+j); the creep stages filter them. Decisions
        # l ≥ nl cannot reach this sample yet: their entries stay zero (filled at the start)
        if want:
            for l in range(nl):
                g = oscale * dn[l] + (skip * dh[0, l] if na > 0 else 0.0)
                dn[l] = g
                vv = g
                for q in range(nc):
                    dz[q, l] = ca[q] * dz[q, l] + (1.0 - ca[q]) * g
                    vv += theta[pm + q] * dz[q, l]
                dY[j, l] = vv
            if want > 1:
                for l in range(nl):
                    for m2 in range(l + 1):
                        c2 = oscale * d2n[l, m2] + (skip * d2h[0, l, m2] if na > 0 else 0.0)
                        d2n[l, m2] = c2
                        vv = c2
                        for q in range(nc):
                            d2z[q, l, m2] = ca[q] * d2z[q, l, m2] + (1.0 - ca[q]) * c2
                            vv += theta[pm + q] * d2z[q, l, m2]
                        d2Y[j, l, m2] = vv
                        d2Y[j, m2, l] = vv
        for i in range(na - 1, 0, -1):
            hist[i] = hist[i - 1]
            if want:
                for l in range(nl):
                    dh[i, l] = dh[i - 1, l]
                    if want > 1:
                        for m2 in range(l + 1):
                            d2h[i, l, m2] = d2h[i - 1, l, m2]
        if na > 0:
            hist[0] = ync
            if want:
                for l in range(nl):
                    dh[0, l] = dn[l]
                    if want > 1:
                        for m2 in range(l + 1):
                            d2h[0, l, m2] = d2n[l, m2]


@numba.njit(cache=True)
def workspace(na, nc, D, Nu, N2, P):
    """Scratch arrays for `predict` (allocated once per controller, reused every period):
    na output lags, nc creep states, D regressor width, Nu decisions, N2 horizon samples,
    P = ``upast.size``."""
    return (np.empty(na), np.empty(nc), np.zeros((na, Nu)), np.zeros((na, Nu, Nu)),
            np.zeros((nc, Nu)), np.zeros((nc, Nu, Nu)), np.zeros((D - na, Nu)), np.empty(Nu),
            np.empty(Nu), np.empty((Nu, Nu)), np.empty(P + N2))


class NarmaxState:
    """A NARMAX model's measured state, kept up to date in a loop, and the model's packed
    arguments for `predict`.

    Each control period brings one measurement y(k−1) (`measured`) and, once the controller
    has decided, one command u(k) (`commanded`). The state is the model's creep-free output
    lags and creep states, inferred from the measurements exactly as training and evaluation
    infer them (`invert_creep`), and the command history its exogenous columns need.

    Parameters
    ----------
    model : NarmaxModel
        The identified model (``family == "narmax"``).
    """

    def __init__(self, model):
        """Pack ``model``'s arguments; the state is zero until `reset`."""
        if getattr(model, "family", None) != "narmax":
            raise ConfigError(f"this controller predicts with a NARMAX model (`workbench train "
                              f"narmax`); {getattr(model, 'family', type(model).__name__)!r} "
                              "models are not supported as its predictor")
        self.model = model
        c, s = model.config, model.scales
        (self.H, self.D, self.na, self.A, self.skip, self.eq, static, self.oscale,
         self.ca) = model.kernel_args()
        if self.eq and list(static) != [0, self.na]:
            raise ConfigError(f"unexpected rest columns {list(static)} in this NARMAX model")
        h, d = self.H, self.D
        W1 = model.theta[:h * d].reshape(h, d)
        self.Wh = np.ascontiguousarray(W1[:, :self.na] @ self.A)
        self.form = FORMS[c.form]
        self.nk, self.nb = c.nk, c.nb
        self.theta = np.ascontiguousarray(model.theta)
        self.creep = model.creep_gains.copy()
        self.den = 1.0 + float(np.sum(self.creep * (1.0 - self.ca)))
        self.s = s
        self.hist = np.zeros(self.na)
        self.z = np.zeros(self.ca.size)
        self.upast = np.zeros(c.nk + c.nb + 2)

    def args(self) -> tuple:
        """The model part of `predict`'s argument list."""
        s = self.s
        return (self.theta, self.H, self.D, self.na, self.Wh, self.skip, self.eq, self.oscale,
                self.ca, self.form, self.nk, self.nb, s.u_mean, s.u_std, s.du_std)

    def normalise(self, y: float) -> float:
        """y [um] in the model's output coordinates."""
        return (y - self.s.y_mean) / self.s.y_std

    def denormalise(self, yn):
        """The model's output coordinates back in um (scalar or array)."""
        return yn * self.s.y_std + self.s.y_mean

    def reset(self, measurement: float, command: float) -> None:
        """At rest: every lag equals the rest values, creep settled there.

        Parameters
        ----------
        measurement : float
            The displacement at rest, µm.
        command : float
            The command at rest, V (fills the command history).
        """
        yn = self.normalise(measurement)
        total = 1.0 + float(np.sum(self.creep))
        self.z[:] = yn / total
        self.hist[:] = yn - float(np.dot(self.creep, self.z))
        self.upast[:] = command

    def measured(self, y: float) -> None:
        """Take in y(k−1) [um]: invert the creep bank for this sample and shift the lags."""
        invert_creep(self.normalise(y), self.creep, self.ca, self.den, self.hist, self.z)

    def commanded(self, u: float) -> None:
        """Take in the command u(k) [V] actually applied."""
        self.upast[1:] = self.upast[:-1]
        self.upast[0] = u

    def one_step(self, du: float, work) -> float:
        """The model's ŷ(k) (normalised) for u(k) = u(k−1) + ``du``, from the current state,
        without changing it. ``work`` comes from `workspace(na, nc, D, 1, 1, upast.size)`."""
        U, y = np.array([du]), np.empty(1)
        predict(*self.args(), self.hist, self.z, self.upast, U, 1, 0, y, np.empty((1, 1)),
                np.empty((1, 1, 1)), work)
        return float(y[0])
