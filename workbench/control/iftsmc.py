"""GRU feedforward + integral fast terminal sliding mode control (`003_…` §2.6, eq. 4–19).

    e = x − x_ref                                                   (4)
    u_c = u_ann + u_smc,  u_smc = u_eq + u_sw                       (5), (6)
    u_sw = −K tanh(β s)                                             (7), tanh for sign
    s = ė + α e + λ (∫e dt)^{p/q}                                   (8)
    u_eq = (b/d) ė + (k/d) e − (m/d) α ė − (m/d) λ (p/q) e (∫e dt)^{(p−q)/q}    (19)

u_ann is the GRU inverse model (displacement → command) fed the reference; m/d, b/d, k/d are
the second-order plant of eq. 9 identified from the GRU's own training record
(`workbench.models.second_order`), never read from a simulator.

Readings of the paper, each a decision:
- Eq. 19 as printed also subtracts u_sw and the unknown lumped uncertainty ρ. Subtracting u_sw
  would cancel the switching term from u_c altogether, and ρ is unknown by definition; the
  Lyapunov step (eq. 23) keeps −(d/m)K sign(s) and ρ, which is u_eq without both. That is
  the u_eq used here.
- Table 3 has p = 2, q = 3 although the text asks 1 < p/q < 2; the defaults are p = 3, q = 2,
  the text's condition (Table 3's pair read as swapped). With p/q = 2/3 the power's slope is
  infinite where the integral crosses zero — where a tracking loop keeps it — so the integral
  term turns the gauge's noise into stage motion: on `pk4fyc2` at 1 Hz, IAE-tuned either way,
  the true RMSE is 18.8 nm with 2/3 and 8.7 nm with 3/2 (docs/control.md). The power is the
  sign-preserving ``sign(z)|z|^{p/q}``, so a negative integral keeps its sign, and in eq. 19
  the factor ``|∫e|^{(p−q)/q}`` (singular at 0 when p < q) is taken with |∫e| ≥ 1e-9 µm·s.
- Units: µm, s and V, the units of the rest of the workbench. Table 3's gains are the
  config's defaults (``tune = false`` runs them as given; in these units they diverge). As in
  the paper ("online tuning … based on the IAE"), α, λ, K, β are IAE-tuned on a twin before
  the trial, from gains the user gives or else from `plant_scaled_start`.
- ė is a backward difference through a first-order low-pass (``derivative_hz``): sensor noise
  differentiated at the control rate would otherwise dominate s.
- The error at step k is the same-instant error y(k−1) − r(k−1); anti-windup stops the
  integral while the command is saturated and the error pushes further into the limit.
- The GRU was identified at its record's rate (10 kHz in `003_…`); at a slower control rate
  it is stepped rate_model/rate_control times per control period through the linearly
  interpolated reference (`GruInverse`), so its recurrent dynamics run at the rate they were
  learned at.

Ablations: ``feedforward = false`` drops u_ann, ``equivalent = false`` drops u_eq.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from workbench.control.base import ControllerBase, Limits, internal
from workbench.control.feedforward import GruInverse
from workbench.errors import ConfigError

CHANNELS = (
    internal("error", "um", "e = y(k−1) − r(k−1), eq. 4"),
    internal("surface", "um/s", "sliding surface s, eq. 8"),
    internal("integral", "um·s", "∫e dt after anti-windup"),
    internal("u_ann", "V", "GRU inverse feedforward"),
    internal("u_eq", "V", "equivalent control, eq. 19"),
    internal("u_sw", "V", "switching control −K tanh(βs), eq. 7"),
)


@dataclass(frozen=True)
class IftsmcConfig:
    """Gains of the integral fast terminal sliding mode controller of `003_…` (Table 3):
    α [1/s], λ, K [V], β [s/µm], the exponents p/q (1 < p/q < 2), the derivative filter's
    corner [Hz], and which parts run (tuning, the GRU feedforward, the equivalent control)."""

    alpha: float = 100.0        # 1/s          (Table 3)
    lam: float = 20.0           # µm^(1−p/q)/s^(1+p/q)
    K: float = 50.0             # V
    beta: float = 0.1           # s/µm
    p: int = 3                  # Table 3 prints p = 2, q = 3 (above)
    q: int = 2
    derivative_hz: float = 100.0
    tune: bool = True
    feedforward: bool = True
    equivalent: bool = True

    def __post_init__(self) -> None:
        for name in ("alpha", "lam", "K", "beta", "derivative_hz"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ConfigError(f"iftsmc {name} must be a finite number ≥ 0, got {v}")
        if self.p <= 0 or self.q <= 0:
            raise ConfigError(f"iftsmc p and q must be positive integers, got {self.p}, {self.q}")


def _spow(z: float, a: float) -> float:
    return math.copysign(abs(z) ** a, z)


class IftsmcController(ControllerBase):
    """IFTSMC with a GRU inverse feedforward (`003_…`): u = u_ff + u_eq + u_sw, the
    equivalent control from the second-order plant the GRU's training identified (eq. 9).

    Parameters
    ----------
    model : GruModel
        An inverse GRU (displacement → command) that records its second-order plant.
    limits : Limits
        The command range [V] and slew limit.
    rate_hz : float
        Control rate [Hz]; it must divide the model's rate.
    config : IftsmcConfig
        Gains and switches.
    """

    name = "iftsmc"
    channels = CHANNELS
    preview = 1

    def __init__(self, model, limits: Limits, rate_hz: float, config: IftsmcConfig):
        self.ann = GruInverse(model, rate_hz)
        plant2 = getattr(model, "second_order", None)
        if not plant2:
            raise ConfigError("this GRU model records no second-order plant (eq. 9) for u_eq; "
                              "retrain it with this version of `workbench train gru --inverse`")
        self.model, self.limits, self.config = model, limits, config
        self.ts = 1.0 / rate_hz
        self.m_d, self.b_d, self.k_d = (plant2["m_over_d"], plant2["b_over_d"],
                                        plant2["k_over_d"])
        tau = 1.0 / (2 * math.pi * config.derivative_hz) if config.derivative_hz > 0 else 0.0
        self._a = tau / (tau + self.ts)
        self.internals = {ch.name[4:]: 0.0 for ch in CHANNELS}

    def reset(self, *, measurement: float, command: float) -> None:
        self.ann.reset(measurement)
        self.u0 = self.u = command
        self.e_prev = self.de = self.i = 0.0
        self.r_last = measurement

    def step(self, *, reference, measurement: float) -> float:
        c = self.config
        r = float(reference[0])
        e = measurement - self.r_last                     # eq. 4, same instant
        self.r_last = r
        self.de = self._a * self.de + (1.0 - self._a) * (e - self.e_prev) / self.ts
        self.e_prev = e
        de, i = self.de, self.i
        s = de + c.alpha * e + c.lam * _spow(i, c.p / c.q)                    # eq. 8
        u_sw = -c.K * math.tanh(c.beta * s)                                   # eq. 7
        u_eq = 0.0
        if c.equivalent:                                                      # eq. 19
            power = max(abs(i), 1e-9) ** ((c.p - c.q) / c.q)
            u_eq = (self.b_d * de + self.k_d * e - self.m_d * c.alpha * de
                    - self.m_d * c.lam * (c.p / c.q) * e * power)
        u_ann = self.ann(r) if c.feedforward else self.u0
        raw = u_ann + u_eq + u_sw                                             # eq. 5–6
        if not math.isfinite(raw):
            raw = self.u
        u = self.limits.clamp(raw, self.u)
        pushing = (u != raw) and ((raw > u) == (e < 0))
        if not pushing:
            self.i += e * self.ts
        self.u = u
        it = self.internals
        it["error"], it["surface"], it["integral"] = e, s, self.i
        it["u_ann"], it["u_eq"], it["u_sw"] = u_ann, u_eq, u_sw
        return u

    def describe(self) -> dict:
        return {"controller": self.name, "config": asdict(self.config),
                "second_order": {"m_over_d": self.m_d, "b_over_d": self.b_d,
                                 "k_over_d": self.k_d},
                "gru_substeps": self.ann.sub}


def plant_scaled_start(gain_um_per_v: float, config: IftsmcConfig, span_v: float, *,
                       k_over_d: float = 0.0, b_over_d: float = 0.0,
                       integral_um_s: float = 1e-3) -> np.ndarray:
    """(α, λ, K, β) whose small-signal law, u_eq included, is the PID tuner's own start for
    this stage — kp = 0.1/g, ki = 2π·50/g, kd = 1e-5/g. Linearised, u_sw + u_eq is
    −Kβ(ė + αe + λ'∫e) + (b/d)ė + (k/d)e, with λ' the slope of λ·sign(z)|z|^{p/q} at
    |∫e| = ``integral_um_s``; u_eq feeds the error back positively (it cancels the stage's
    own stiffness, eq. 15), so the start adds its k/d and b/d to kp and kd. K is half the
    command span (tanh mostly linear). Table 3's numbers are in the paper's units and,
    taken as µm, s and V, diverge on this stage.

    Parameters
    ----------
    gain_um_per_v : float
        The stage's static gain [µm/V].
    config : IftsmcConfig
        Supplies the exponents p/q.
    span_v : float
        The command span [V].
    k_over_d, b_over_d : float
        The identified second-order plant's stiffness and damping over its input gain
        [V/µm, V·s/µm].
    integral_um_s : float
        The |∫e| [µm·s] at which the power law is linearised.
    """
    g = abs(gain_um_per_v)
    kp, ki, kd = 0.1 / g + k_over_d, 2 * math.pi * 50 / g, 1e-5 / g + b_over_d
    a = config.p / config.q
    K = span_v / 2
    lam = (ki / kd) / (a * integral_um_s ** (a - 1.0))
    return np.array([kp / kd, lam, K, kd / K])
