"""Delay-robust multi-step NMPC (`000_…`): multi-step NARMAX, Algorithm 1, EKF fusion.

The reading a controller gets at period k is y_s = y(k−1), the last sample of the record the
model was identified on; on a stage whose reading is nk periods late (`selfsensing250`: one
sensor period, sometimes two) that sample measured the stage at k−1−nk. The model was
identified with that latency (`train multistep` finds nk from the record), so its horizon
ŷ(k) … ŷ(k+np−1) of readings is, in the stage's time, x̂(k−1−nk) … : its first nk outputs are
where the stage is *now* (fixed by commands already applied), the other np − nk are what the
decisions U = [u(k) … u(k+np−nk−1)] move, and those are put on r(k), r(k+1), …. Each period:

1. **EKF fusion** (eq. 20–29): the prediction ŷ⁻ of this reading, made one period ago through
   the applied command, is fused with y_s: P⁻ = g P g + Q, K = P⁻/(P⁻ + R), ŷ = ŷ⁻ +
   K(y_s − ŷ⁻), P = (1 − K)P⁻, with g = ∂ŷ⁻/∂ŷ(k−2) from the network (the text calls Q, R,
   P, K, h scalars but gives g two entries; the state is the scalar displacement, so g is the
   scalar ∂ŷ⁻/∂ŷ, h = 1). R adapts (eq. 27–29): ρ = (ŷ⁻ − y_s(k−1))² / ((y_s(k) −
   y_s(k−1))² + 2σ²) over the last n_r periods, R = c_R1 + c_R2·S(max ρ), S(x) = 1/(1 +
   e^{−a(x−b)}): when the model says the stage moved and the reading did not, the reading is
   stale (the sensor's sample did not arrive) and the model is trusted. Eq. 27 as printed puts
   the command's move Δu² over Δy_s² + 0.1 in units the paper does not give; here the move is
   the model's predicted move of the reading and 0.1 is the variance of a difference of two
   readings, 2σ² (σ the sensor noise, c_R1 = σ² by default), so that ρ is about 1 for a fresh
   reading at any speed. **Bounded staleness** (not in the paper): the estimate may lean on
   the model (R's stale term above P⁻, so K < ½) for at most ``max_stale`` periods in a row
   (default np, the horizon the network was trained to predict open loop); the next reading
   is then fused as fresh. Eq. 27 reads a gap between the model and the last reading as a
   missing move, so once the estimate has drifted from the readings, ρ stays high near every
   turning point and the filter would follow the model alone (measured: a 0.4 µm offset for
   60 periods at 1 Hz). A sensor late by a period or two cannot explain a longer run; drift
   can.
2. **Multi-step prediction** (eq. 2): one call of the network gives the horizon from the fused
   history and U.
3. **Reference** (eq. 9): R_i = r(k) + i·2(r(k+1) − r(k))/(np − 1) for the decisions' outputs
   (``interpolate = false`` takes the true preview instead).
4. **Algorithm 1** (eq. 10–17): LM on J = ‖f(U) − R‖² + b‖ΔU‖², λ0 = τ max diag(GᵀG), gain
   ratio, λ·2 below 0.25 and λ/3 above 0.75, U clipped to the command range, at most
   ``max_iter`` iterations.
5. **Initial guess**: MFNN2 (a `feedforward` model, ``mfnn2 = models/NAME``) for u(k) with the
   rest of the previous solution shifted; without it, the previous solution shifted.
6. **Accumulated-error compensation** (eq. 18–19): c(k) = g_c Σ (r(i) − ŷ(i)) with ŷ(i) the
   fused reading and r(i) the reference of the instant it measured, u_out = u(k) + c(k).

Switches for the ablation table: ``ekf = false``, ``gc = 0`` (no compensation),
``interpolate = false``, ``b = 0`` (no ΔU penalty), ``mfnn2 = ""``. The paper gives no
numbers for b, g_c, c_Q, c_R2, a, b; the defaults are the best of a small sweep on
`selfsensing250` (docs/control.md), in µm, V and control periods.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

import numpy as np

from workbench.control.base import ControllerBase, Limits, internal
from workbench.control.multistep_kernels import (forward, interpolated_reference, shift_in,
                                                 solve)
from workbench.errors import ConfigError
from workbench.models.lagged import LaggedModel

NOISE_UM = 1e-3  # σ where neither the plant nor the user gives the reading's noise


@dataclass(frozen=True)
class MultistepConfig:
    """Settings of the multi-step NMPC of `000_…`: the ΔU penalty b [µm²/V²], LM's initial
    damping factor τ, iterations and tolerance ε [µm²], the accumulated-error gain g_c
    [V/(µm·period)] (eq. 18), the delayed-feedback EKF (its noise [µm], Q and R variances
    [µm²], the sigmoid on the staleness ratio ρ, eqs. 27–29) and an optional MFNN2
    feedforward."""

    b: float = 1e-4            # ΔU penalty, µm² per V²
    tau: float = 1e-3          # λ0 = τ max diag(GᵀG)
    max_iter: int = 3
    eps: float = 1e-12         # stop when ‖Ŷ − R‖² < ε [µm²]
    gc: float = 0.0            # accumulated-error gain, V per µm·period (eq. 18)
    ekf: bool = True
    noise_um: float | None = None  # σ of a reading (default: the plant's, else NOISE_UM)
    c_q: float = 1e-4          # µm²: Q, the model's one-step error variance
    c_r1: float | None = None  # µm²: R when the reading is fresh (default σ²)
    c_r2: float = 1.0          # µm²: added when it is stale
    a: float = 1.0             # sigmoid slope on ρ
    b_s: float = 10.0          # sigmoid threshold on max ρ
    n_r: int = 1               # ratios kept
    max_stale: int | None = None  # periods in a row leaning on the model (default: np)
    interpolate: bool = True
    mfnn2: str = ""            # models/NAME of a `feedforward` model

    def __post_init__(self) -> None:
        if not (self.b >= 0 and self.tau > 0 and self.max_iter >= 1 and self.n_r >= 1
                and (self.max_stale is None or self.max_stale >= 1)
                and min(self.c_q, self.c_r2, self.a, self.b_s, self.gc) >= 0
                and (self.c_r1 is None or self.c_r1 >= 0)
                and (self.noise_um is None or self.noise_um > 0)):
            raise ConfigError("nmpc-multistep needs b ≥ 0, τ > 0, max_iter ≥ 1, n_r ≥ 1, "
                              "max_stale ≥ 1, noise_um > 0 and non-negative gc, c_q, c_r1, "
                              "c_r2, a, b_s")

    @property
    def sigma(self) -> float:
        return self.noise_um if self.noise_um is not None else NOISE_UM


CHANNELS = (
    internal("fused", "um", "EKF estimate ŷ(k−1) of the last reading's sample"),
    internal("stage_now", "um", "estimate of the stage's position now (the horizon's first "
             "output; the fused reading itself when the reading has no latency)"),
    internal("gain", "", "Kalman gain K"),
    internal("r_noise", "um²", "adaptive R (eq. 28)"),
    internal("ratio_max", "", "max ρ over the last n_r periods (eq. 27)"),
    internal("compensation", "V", "accumulated-error compensation c(k) (eq. 18)"),
    internal("cost", "", "J after the LM iterations"),
    internal("predicted", "um", "ŷ(k): the next reading as this command predicts it"),
)


class MultistepNmpc(ControllerBase):
    """The multi-step NARMAX predictive controller of `000_…`: one network call predicts the
    horizon of readings (eq. 2), LM chooses the commands (Algorithm 1, eqs. 10–17; the
    reference of eq. 9 and the compensation of eq. 18), and the EKF fuses the model's
    prediction with the late reading to estimate where the stage is now (eqs. 20–29).

    Parameters
    ----------
    model : LaggedModel
        A ``multistep`` model from command [V] to displacement [µm].
    limits : Limits
        The command range [V] and slew limit.
    config : MultistepConfig
        Penalties, solver and EKF settings.
    mfnn2 : LaggedModel, optional
        A ``feedforward`` model whose output is added to the command.
    """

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
        if config.c_r1 is None:
            config = replace(config, c_r1=config.sigma ** 2)
        self.model, self.limits, self.config, self.mfnn2 = model, limits, config, mfnn2
        self.net = model.kernel_net()
        lags, is_y = self.net[7], self.net[8]
        self.np = len(c.targets)
        self.nU = int(np.sum(~is_y & (lags < 0)))
        if self.nU < 1:
            raise ConfigError("this multi-step model sees no future command: it cannot plan")
        self.first = self.np - self.nU  # outputs fixed by applied commands: the latency
        if config.max_stale is None:  # the horizon the network was trained to predict
            self.config = config = replace(config, max_stale=self.np)
        self.na = int(lags[is_y].max()) + 1
        self.nu_past = int(max(lags[~is_y].max(), 0)) + 1
        self._f = np.empty(self.np)
        self._Jf = np.empty((self.np, self.nU))
        self._out = np.empty(4)
        self._R = np.empty(self.nU)
        self._applied = np.empty(self.nU)
        self.sqrt_b = math.sqrt(config.b)
        self.internals = {ch.name[4:]: 0.0 for ch in CHANNELS}

    def reset(self, *, measurement: float, command: float) -> None:
        self.yh = np.full(self.na, measurement)
        self.uh = np.full(self.nu_past, command)
        self.U = np.full(self.nU, command)
        self.ys_prev = measurement
        self.pred = measurement       # ŷ⁻ of the sample the next reading shows
        self.g = 1.0
        self.P = self.config.c_q
        self.ratios = np.zeros(self.config.n_r)
        self.on_model = 0             # periods in a row the estimate followed the model
        self.acc = 0.0
        self.r_hist = np.full(self.first + 1, measurement)  # r(k−1) … r(k−1−nk)

    def _fuse(self, ys: float) -> float:
        c = self.config
        moved = self.pred - self.ys_prev
        rho = moved * moved / ((ys - self.ys_prev) ** 2 + 2.0 * c.sigma ** 2)     # eq. 27
        shift_in(self.ratios, rho)
        top = float(self.ratios.max())
        R = c.c_r1 + c.c_r2 / (1.0 + math.exp(-min(c.a * (top - c.b_s), 700.0)))  # eq. 28–29
        p_minus = self.g * self.P * self.g + c.c_q                                # eq. 23
        self.on_model = self.on_model + 1 if R - c.c_r1 > p_minus else 0
        if self.on_model > c.max_stale:  # drift, not a late sensor: fuse it as fresh
            R, self.on_model = c.c_r1, 0
            self.ratios[:] = 0.0
        K = p_minus / (p_minus + R)                                               # eq. 24
        self.P = (1.0 - K) * p_minus                                              # eq. 25
        fused = self.pred + K * (ys - self.pred)                                  # eq. 26
        it = self.internals
        it["gain"], it["r_noise"], it["ratio_max"] = K, R, top
        return fused

    def step(self, *, reference, measurement: float) -> float:
        c = self.config
        ys = float(measurement)
        y = self._fuse(ys) if c.ekf else ys
        self.ys_prev = ys
        shift_in(self.yh, y)
        r0, r1 = float(reference[0]), float(reference[1])
        U = self.U
        U[:-1] = U[1:].copy()  # initial guess: the previous solution shifted …
        if self.mfnn2 is not None:  # … with MFNN2's u(k) first
            U[0] = self._mfnn2(r0)
        if c.interpolate:                                                         # eq. 9
            interpolated_reference(r0, r1, self.np, self._R)
        else:
            n = min(self.nU, len(reference))
            self._R[:n] = reference[:n]
            self._R[n:] = reference[n - 1]
        solve(*self.net, self.yh, self.uh, U, self._R, self.first, self.uh[0], self.sqrt_b,
              c.tau, self.limits.lo, self.limits.hi, c.max_iter, c.eps, self._out)
        self.acc += self.r_hist[-1] - y                                           # eq. 18
        shift_in(self.r_hist, r0)
        comp = c.gc * self.acc
        u = self.limits.clamp(U[0] + comp, self.uh[0])                            # eq. 19
        applied = self._applied
        applied[:] = U
        applied[0] = u
        self.g = forward(*self.net, self.yh, self.uh, applied, self._f, self._Jf)
        self.pred = float(self._f[0])
        shift_in(self.uh, u)
        it = self.internals
        it["fused"], it["compensation"], it["cost"] = y, comp, self._out[1]
        it["predicted"] = self.pred
        it["stage_now"] = float(self._f[self.first - 1]) if self.first > 0 else y
        return u

    def _mfnn2(self, r0: float) -> float:
        m = self.mfnn2
        row = []
        for col, lag in m.config.terms:
            if col == "displacement":
                row.append(r0 if lag < 0 else self.yh[min(lag, self.na - 1)])
            else:
                row.append(self.uh[min(lag, self.nu_past - 1)])
        inc = float(m.forward(m.normalised(np.array([row])))[0, 0])
        return min(self.limits.hi, max(self.limits.lo, self.uh[0] + inc))

    def describe(self) -> dict:
        return {"controller": self.name, "config": asdict(self.config),
                "horizon": self.np, "latency_periods": self.first,
                "mfnn2": self.mfnn2 is not None}
