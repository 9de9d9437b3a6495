"""Delay-robust multi-step NMPC (`000_…`): multi-step NARMAX, Algorithm 1, EKF fusion.

Each period k, with the sensor's (late) reading y_s and the commands applied so far:

1. **EKF fusion** (eq. 20–29): the prediction ŷ⁻ of the last sample, made one period ago
   through the applied command, is fused with y_s: P⁻ = g P g + Q, K = P⁻/(P⁻ + R),
   ŷ = ŷ⁻ + K(y_s − ŷ⁻), P = (1 − K)P⁻, with g = ∂ŷ⁻/∂ŷ(k−2) from the network. R adapts:
   ρ = (u(k−1) − u(k−2))² / ((y_s(k) − y_s(k−1))² + 0.1) over the last n_r periods, R = c_R1 +
   c_R2·S(max ρ), S(x) = 1/(1 + e^{−a(x−b)}): when the command moves and the feedback does not,
   the reading is stale and the model is trusted. The text calls Q, R, P, K, h scalars but
   gives g two entries (∂/∂ŷ and ∂/∂u); the state is the scalar displacement, so g is the
   scalar ∂ŷ⁻/∂ŷ(k−2) (the NOTES' consistent reading), h = 1.
2. **Multi-step prediction** (eq. 2): one call of the network gives ŷ(k … k+np−1) from the fused
   history and U = [u(k) … u(k+np−1)].
3. **Reference** (eq. 9): R_i = r(k) + i·2(r(k+1) − r(k))/(np − 1), i = 0 … np−1 — the paper's
   interpolation from r(k) through r(k+1) (``interpolate = false`` uses the true preview).
4. **Algorithm 1** (eq. 10–17): LM on J = ‖f(U) − R‖² + b‖ΔU‖², λ0 = τ max diag(GᵀG), gain
   ratio, λ·2 below 0.25 and λ/3 above 0.75, U clipped to the command range, at most
   ``max_iter`` iterations (1: the initial guess makes one enough).
5. **Initial guess**: MFNN2 (a `feedforward` model, ``mfnn2 = models/NAME``) for u(k) with the
   rest of the previous solution shifted; without it, the previous solution shifted.
6. **Accumulated-error compensation** (eq. 18–19): c(k) = g_c Σ (r(i) − ŷ(i)),
   u_out = u(k) + c(k).

Switches for the ablation table: ``ekf = false``, ``gc = 0`` (no compensation),
``interpolate = false``, ``b = 0`` (no ΔU penalty), ``mfnn2 = ""``. The paper gives no
numbers for b, g_c, c_Q, c_R1, c_R2, a, b; the defaults are the best of a small sweep on
`selfsensing250` (docs/control.md), in µm, V and control periods.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from workbench.control.base import ControllerBase, Limits, internal
from workbench.control.multistep_kernels import forward, plan, shift_in
from workbench.errors import ConfigError
from workbench.models.lagged import LaggedModel


@dataclass(frozen=True)
class MultistepConfig:
    b: float = 0.1             # ΔU penalty, per V² against µm²
    tau: float = 1e-3          # λ0 = τ max diag(GᵀG)
    max_iter: int = 1
    eps: float = 1e-12         # stop when ‖Ŷ − R‖² < ε
    gc: float = 0.3            # accumulated-error gain, V per µm·period (eq. 18)
    ekf: bool = True
    c_q: float = 1e-3          # µm²
    c_r1: float = 1e-4         # µm²: R when the feedback keeps up
    c_r2: float = 1.0          # µm²: added when it lags
    a: float = 1.0             # sigmoid slope: S(0) = 4.5e-5, R ≈ c_R1 at rest
    b_s: float = 30.0          # sigmoid threshold on max ρ
    n_r: int = 3               # ratios kept
    interpolate: bool = True
    mfnn2: str = ""            # models/NAME of a `feedforward` model

    def __post_init__(self) -> None:
        if not (self.b >= 0 and self.tau > 0 and self.max_iter >= 1 and self.n_r >= 1
                and min(self.c_q, self.c_r1, self.c_r2, self.a, self.b_s) >= 0):
            raise ConfigError("nmpc-multistep needs b ≥ 0, τ > 0, max_iter ≥ 1, n_r ≥ 1 and "
                              "non-negative c_q, c_r1, c_r2, a, b_s")


CHANNELS = (
    internal("fused", "um", "EKF estimate ŷ(k−1) of the displacement the reading lags"),
    internal("gain", "", "Kalman gain K"),
    internal("r_noise", "um²", "adaptive R (eq. 28)"),
    internal("ratio_max", "", "max ρ over the last n_r periods (eq. 27)"),
    internal("compensation", "V", "accumulated-error compensation c(k) (eq. 18)"),
    internal("cost", "", "J after the LM iterations"),
    internal("predicted", "um", "ŷ(k): the sample this command produces"),
)


class MultistepNmpc(ControllerBase):
    name = "nmpc-multistep"
    channels = CHANNELS
    preview = 2

    def __init__(self, model, limits: Limits, config: MultistepConfig, mfnn2=None):
        if not (isinstance(model, LaggedModel) and model.family == "multistep"):
            raise ConfigError("nmpc-multistep predicts with a multi-step NARMAX model "
                              "(`workbench train multistep …`)")
        c = model.config
        if any(col not in ("displacement", "command") for col, _ in c.terms):
            raise ConfigError("nmpc-multistep needs a model from command to displacement")
        self.model, self.limits, self.config, self.mfnn2 = model, limits, config, mfnn2
        self.lags = np.array([lag for _, lag in c.terms], dtype=np.int64)
        self.is_y = np.array([col == "displacement" for col, _ in c.terms])
        self.np = len(c.targets)
        self.na = int(self.lags[self.is_y].max()) + 1
        u_lags = self.lags[~self.is_y]
        self.nu_past = int(max(u_lags.max(), 0)) + 1
        self.net = (np.ascontiguousarray(model.W1), np.ascontiguousarray(model.b1),
                    np.ascontiguousarray(model.W2), np.ascontiguousarray(model.b2),
                    np.ascontiguousarray(model.t_std), np.ascontiguousarray(model.x_mean),
                    np.ascontiguousarray(model.x_std), self.lags, self.is_y)
        self._f = np.empty(self.np)
        self._Jf = np.empty((self.np, self.np))
        self._out = np.empty(4)
        self._R = np.empty(self.np)
        self._applied = np.empty(self.np)
        self.sqrt_b = math.sqrt(config.b)
        self.internals = {ch.name[4:]: 0.0 for ch in CHANNELS}

    def reset(self, *, measurement: float, command: float) -> None:
        self.yh = np.full(self.na, measurement)
        self.uh = np.full(self.nu_past, command)
        self.U = np.full(self.np, command)
        self.u_prev2 = command
        self.ys_prev = measurement
        self.pred = measurement       # ŷ⁻ of the sample the next reading shows
        self.g = 1.0
        self.P = self.config.c_q
        self.ratios = np.zeros(self.config.n_r)
        self.acc = 0.0
        self.r_last = measurement

    def _fuse(self, ys: float) -> float:
        c = self.config
        du = self.uh[0] - self.u_prev2
        rho = du * du / ((ys - self.ys_prev) ** 2 + 0.1)                      # eq. 27
        shift_in(self.ratios, rho)
        top = float(self.ratios.max())
        R = c.c_r1 + c.c_r2 / (1.0 + math.exp(-c.a * (top - c.b_s)))           # eq. 28–29
        p_minus = self.g * self.P * self.g + c.c_q                             # eq. 22
        K = p_minus / (p_minus + R)                                            # eq. 23
        self.P = (1.0 - K) * p_minus                                           # eq. 24
        fused = self.pred + K * (ys - self.pred)                               # eq. 26
        it = self.internals
        it["gain"], it["r_noise"], it["ratio_max"] = K, R, top
        return fused

    def step(self, *, reference, measurement: float) -> float:
        c = self.config
        ys = measurement
        y = self._fuse(ys) if c.ekf else ys
        self.ys_prev = ys
        shift_in(self.yh, y)
        r0, r1 = float(reference[0]), float(reference[1])
        U = self.U
        U[:-1] = U[1:]  # initial guess: the previous solution shifted …
        if self.mfnn2 is not None:  # … with MFNN2's u(k) first
            U[0] = self._mfnn2(r0)
        if not c.interpolate:
            self._R[:] = np.concatenate((reference, np.full(self.np, reference[-1])))[:self.np]
        plan(*self.net, self.yh, self.uh, U, self._R, r0, r1, c.interpolate,      # eq. 9–17
             self.sqrt_b, c.tau, self.limits.lo, self.limits.hi, c.max_iter, c.eps, self._out)
        self.acc += self.r_last - y                                            # eq. 18
        self.r_last = r0
        comp = c.gc * self.acc
        u = self.limits.clamp(U[0] + comp, self.uh[0])                         # eq. 19
        applied = self._applied
        applied[:] = U
        applied[0] = u
        self.g = forward(*self.net, self.yh, self.uh, applied, self._f, self._Jf)
        self.pred = float(self._f[0])
        self.u_prev2 = self.uh[0]
        shift_in(self.uh, u)
        it = self.internals
        it["fused"], it["compensation"], it["cost"] = y, comp, self._out[1]
        it["predicted"] = self.pred
        return u

    def _mfnn2(self, r0: float) -> float:
        m = self.mfnn2
        row = []
        for col, lag in m.config.terms:
            if col == "displacement":
                row.append(r0 if lag < 0 else self.yh[min(lag, self.na - 1)])
            else:
                row.append(self.uh[min(lag, self.nu_past - 1)])
        x = (np.array(row) - m.x_mean) / m.x_std
        inc = float(m.forward(x[None])[0, 0])
        return min(self.limits.hi, max(self.limits.lo, self.uh[0] + inc))

    def describe(self) -> dict:
        return {"controller": self.name, "config": asdict(self.config),
                "horizon": self.np, "mfnn2": self.mfnn2 is not None}
