"""DL-MPC: the dynamic-linearised neural-network MPC of `004_…` §II-B (eq. 4–6).

Each period the NARMAX model is linearised by a first-order Taylor expansion at the current
regressor (eq. 4): p(k) = Σ a_i p(k−i) + Σ b_i v(k−i) + ζ. Differencing removes ζ and gives
the j-step predictions in the increments Δv (eq. 5); the quadratic criterion (eq. 6)
Σ (p̂ − p_r)² + ρ Δv² over Ny steps is then minimised in closed form,
ΔV = (GᵀG + ρI)⁻¹ Gᵀ (R − P_free), and v(k) = v(k−1) + Δv(k) is applied.

Reading of the paper for this model: p is the model's creep-free output y_nc (what the
network maps); the creep bank (`docs/models.md`) is linear and is propagated exactly on top,
ŷ = y_nc + Σ c_i z_i. As in `nmpc.py`, e and Δv are taken in the model's normalised units.
The derivatives are central differences of the model's own one-step function (the |Δu| input
is non-smooth at Δu = 0, where a difference quotient gives the mean of both slopes).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numba
import numpy as np

from workbench.control.aim import StageAim
from workbench.control.base import ControllerBase, Limits, internal
from workbench.models.narmax_runtime import NarmaxState, creep_free, predict, workspace
from workbench.errors import ConfigError


@dataclass(frozen=True)
class DlmpcConfig:
    """DL-MPC settings: the prediction horizon Ny [samples] and the move penalty ρ of its
    closed-form law on the model linearised each period."""

    ny: int = 7
    rho: float = 2.0  # measured on p753: ρ ≤ 0.5 chatters (the closed form has no line search)

    def __post_init__(self) -> None:
        if not 1 <= self.ny <= 64 or not (self.rho >= 0 and math.isfinite(self.rho)):
            raise ConfigError(f"DL-MPC needs 1 ≤ Ny ≤ 64 and ρ ≥ 0 (got {self.ny}, {self.rho})")


@numba.njit(cache=True)
def _ync(m, creep, den, hist, z, upast, du0, work):
    """y_nc(k) for u(k) = u(k−1) + du0, normalised; ``m`` is the model's argument tuple."""
    theta, H, D, na, Wh, skip, eq, oscale, ca, form, nk, nb, u_mean, u_std, du_std = m
    U = np.array([du0])
    y = np.empty(1)
    predict(theta, H, D, na, Wh, skip, eq, oscale, ca, form, nk, nb, u_mean, u_std, du_std,
            hist, z, upast, U, 1, 0, y, np.empty((1, 1)), np.empty((1, 1, 1)), work)
    return creep_free(y[0], creep, ca, den, z)


@numba.njit(cache=True)
def linearise(theta, H, D, na, Wh, skip, eq, oscale, ca, form, nk, nb, u_mean, u_std, du_std,
              creep, den, hist, z, upast, direction, a, b):
    """eq. 4: a_i = ∂y_nc(k)/∂y_nc(k−i) (normalised), b_m = ∂y_nc(k)/∂u(k−m) [1/V].

    b_0 is one-sided, in ``direction`` (±1, the way the command is about to move): the
    model's |Δu| input makes the map non-smooth at Δu = 0, and a central difference there
    averages the loading and unloading slopes — a gain error that makes the closed-form
    minimiser overshoot every step."""
    work = workspace(na, ca.size, D, 1, 1, upast.size)
    args = (theta, H, D, na, Wh, skip, eq, oscale, ca, form, nk, nb, u_mean, u_std, du_std)
    h = 1e-6
    hp = hist.copy()
    for i in range(na):
        hp[i] = hist[i] + h
        f1 = _ync(args, creep, den, hp, z, upast, 0.0, work)
        hp[i] = hist[i] - h
        f0 = _ync(args, creep, den, hp, z, upast, 0.0, work)
        hp[i] = hist[i]
        a[i] = (f1 - f0) / (2 * h)
    hu = 1e-6 * u_std
    hd = hu * direction
    b[0] = (_ync(args, creep, den, hist, z, upast, hd, work)
            - _ync(args, creep, den, hist, z, upast, 0.0, work)) / hd
    up = upast.copy()
    for m in range(1, b.size):
        up[m - 1] = upast[m - 1] + hu  # u(k) = u(k−1) + du0 stays put: du0 compensates
        f1 = _ync(args, creep, den, hist, z, up, -hu if m == 1 else 0.0, work)
        up[m - 1] = upast[m - 1] - hu
        f0 = _ync(args, creep, den, hist, z, up, hu if m == 1 else 0.0, work)
        up[m - 1] = upast[m - 1]
        b[m] = (f1 - f0) / (2 * hu)


CHANNELS = (
    internal("a1", "", "linearised output coefficient a_1 (eq. 4)"),
    internal("b0", "1/V", "linearised input coefficient b_0 (eq. 4, normalised output per V)"),
    internal("predicted", "um", "prediction ŷ(k) of the sample this command produces"),
)


class DlmpcController(ControllerBase):
    """Predictive control on the NARMAX linearised around each period's state (a closed-form
    law, no iterations), on creep-free outputs.

    Parameters
    ----------
    model : NarmaxModel
        The identified model.
    limits : Limits
        The command range [V] and slew limit.
    config : DlmpcConfig
        Horizon and penalty.
    latency_periods : float
        The reading's latency in control periods (the stage aim).
    """

    name = "dlmpc"
    channels = CHANNELS

    def __init__(self, model, limits: Limits, config: DlmpcConfig = DlmpcConfig(), *,
                 latency_periods: float = 0.0):
        self.config, self.limits = config, limits
        self.aim = StageAim(latency_periods)
        self.state = NarmaxState(model)
        self.preview = config.ny
        st = self.state
        self.a = np.zeros(st.na)
        self.b = np.zeros(st.nk + st.nb + 1)
        self.internals = {c.name[4:]: 0.0 for c in CHANNELS}
        self.dp = np.zeros(max(st.na, 1))  # creep-free output increments, newest first
        self._prev = 0.0

    def reset(self, *, measurement: float, command: float) -> None:
        self.state.reset(measurement, command)
        self.dp[:] = 0.0
        self._prev = float(self.state.hist[0]) if self.state.na else 0.0
        self.u = command
        self.aim.reset(measurement)

    def step(self, *, reference, measurement: float) -> float:
        st, c = self.state, self.config
        if self.aim.active:  # aim the stage: r at the instants the readings measure
            reference = self.aim.shift(np.asarray(reference[:c.ny], dtype=np.float64))
        st.measured(measurement)
        if st.na:
            self.dp[1:] = self.dp[:-1]
            self.dp[0] = st.hist[0] - self._prev
            self._prev = float(st.hist[0])
        r0 = float(reference[0])
        direction = 1.0 if r0 >= measurement else -1.0
        linearise(*st.args(), st.creep, st.den, st.hist, st.z, st.upast, direction, self.a,
                  self.b)
        ny, na, nbk = c.ny, st.na, self.b.size
        du_past = st.upast[:-1] - st.upast[1:]  # Δu(k−1), Δu(k−2), …

        def response(dv: np.ndarray) -> np.ndarray:
            """eq. 5 from the measured state, plus the creep bank on top."""
            dp = list(self.dp[:na])
            p = float(st.hist[0]) if na else 0.0
            z = st.z.copy()
            out = np.empty(ny)
            for j in range(ny):
                inc = sum(self.a[i] * dp[i] for i in range(na))
                for m in range(nbk):
                    i = j - m
                    inc += self.b[m] * (dv[i] if i >= 0 else du_past[-i - 1])
                p += inc
                z = st.ca * z + (1.0 - st.ca) * p
                out[j] = p + float(np.dot(st.creep, z))
                dp = [inc] + dp[:-1]
            return out

        free = response(np.zeros(ny))
        G = np.column_stack([response(np.eye(ny)[i]) - free for i in range(ny)])
        R = (np.asarray(reference[:ny], dtype=np.float64) - st.s.y_mean) / st.s.y_std
        rho = c.rho / st.s.u_std ** 2
        dv = np.linalg.solve(G.T @ G + rho * np.eye(ny), G.T @ (R - free))
        u = self.limits.clamp(self.u + float(dv[0]), self.u)
        if not math.isfinite(u):
            u = self.u
        pred = free[0] + G[0, 0] * (u - self.u)
        st.commanded(u)
        self.u = u
        self.internals.update(a1=float(self.a[0]) if na else 0.0, b0=float(self.b[0]),
                              predicted=float(st.denormalise(pred)))
        return u

    def describe(self) -> dict:
        return {"controller": self.name, "config": asdict(self.config),
                "latency_periods": self.aim.latency}
