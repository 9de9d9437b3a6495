"""The ensemble a robust tuner optimises against: the linearised twin perturbed by what its
model does not know.

Members, one perturbation each, all with the model's residual as white noise on the reading:
the nominal linearised twin; its static gain ×0.5 and ×1.5; one and two more periods of
delay; and, where the plant declares a resonance, that resonance at 0.7× its frequency with
half its damping (a payload of about the stage's effective mass lowers it by 1/√2) — the
stage's own mode divided out and the shifted one put in, both as ZOH equivalents at the
control rate. Gains are accepted only if the closed loop is stable on every member, keeps a
modulus margin of 1/3 on each (its Nyquist curve no nearer −1 than that: a sensitivity peak
Ms ≤ 3, so GM ≥ 1.5 and PM ≥ 19° even there — stable alone would admit a member ringing
forever) and the nominal one meets GM ≥ 2 and PM ≥ 40° (`workbench.tuning.margins`); the
tuner minimises the worst member's IAE.

Everything here is a pure function of (gains, member, reference, seed) — `member_iae`,
`member_radius` — so that the members can be farmed out to processes. A controller that is
not a linear filter (the IFTSMC) cannot be checked on polynomials; `perturbed_twins` gives the
same members as nonlinear twins (`PerturbedTwin`: the twin's reading scaled, filtered and
delayed) for its tuner to score a candidate's worst IAE on.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numba
import numpy as np

from workbench.expm import expm
from workbench.plants.protocol import SteppedPlant
from workbench.tuning.linear import LinearModel
from workbench.tuning.margins import closed_loop_radius, margins, pid_polynomials, response


@dataclass(frozen=True)
class EnsembleSpec:
    """What the ensemble spans and what the tuner accepts (the documented defaults)."""

    gains: tuple[float, ...] = (0.5, 1.5)
    delays: tuple[int, ...] = (1, 2)
    resonance_scale: float = 0.7
    damping_scale: float = 0.5
    gain_margin: float = 2.0  # the nominal member's
    phase_margin_deg: float = 40.0  # the nominal member's
    member_modulus: float = 1.0 / 3.0  # every member's min|1 + L| (Ms ≤ 3: GM ≥ 1.5, PM ≥ 19°)
    pole_radius_max: float = 1.0  # every member's closed-loop poles inside the unit circle

    def as_dict(self) -> dict:
        return {"gains": list(self.gains), "extra_delay_periods": list(self.delays),
                "resonance_scale": self.resonance_scale, "damping_scale": self.damping_scale,
                "gain_margin_min": self.gain_margin,
                "phase_margin_min_deg": self.phase_margin_deg,
                "member_modulus_margin_min": self.member_modulus}


@dataclass(frozen=True)
class Member:
    """One twin of the ensemble as polynomials in q⁻¹ (``a``, ``b``, y [um], u [V]) with the
    white noise [um] on its reading."""

    name: str
    a: np.ndarray = field(repr=False)
    b: np.ndarray = field(repr=False)
    noise_um: float = 0.0

    @property
    def response(self) -> np.ndarray:
        """B/A on `workbench.tuning.margins.GRID` (computed once)."""
        cached = self.__dict__.get("_response")
        if cached is None:
            cached = response(self.b, self.a)
            object.__setattr__(self, "_response", cached)
        return cached


def second_order_zoh(f_hz: float, zeta: float, rate_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """ZOH equivalent of ω²/(s² + 2ζωs + ω²) at ``rate_hz``: (numerator without its leading
    zero, denominator), powers of q⁻¹. From x' = Ax + Bu, y = x₁: [Φ Γ] = e^{[A B; 0 0]T},
    den = det(zI − Φ), num = C adj(zI − Φ) Γ."""
    w, T = 2 * math.pi * f_hz, 1.0 / rate_hz
    M = np.zeros((3, 3))
    M[:2, :2] = [[0.0, 1.0], [-w * w, -2 * zeta * w]]
    M[1, 2] = w * w
    E = expm(M * T)
    phi, gamma = E[:2, :2], E[:2, 2]
    den = np.array([1.0, -np.trace(phi), np.linalg.det(phi)])
    # C adj(zI − Φ) Γ with C = [1, 0]: adj row 0 = [z − Φ11, Φ01]
    num = np.array([gamma[0], phi[0, 1] * gamma[1] - phi[1, 1] * gamma[0]])
    return num, den


def build_members(model: LinearModel, spec: EnsembleSpec, *, noise_um: float,
                  resonance: tuple[float, float] | None) -> tuple[list[Member], list[str]]:
    """The members for ``model``; ``resonance`` is the plant's declared (frequency [Hz],
    damping) or None. Returns the members and notes on what was left out and why."""
    a, b = model.a, model.b
    out = [Member("nominal", a, b, noise_um)]
    out += [Member(f"gain ×{g:g}", a, g * b, noise_um) for g in spec.gains]
    out += [Member(f"+{d} period{'s' if d > 1 else ''} of delay", a,
                   np.concatenate([np.zeros(d), b]), noise_um) for d in spec.delays]
    notes = []
    if resonance is None:
        notes.append("the plant declares no resonance: not shifted")
    else:
        f, zeta = resonance
        n0, d0 = second_order_zoh(f, zeta, model.rate_hz)
        n1, d1 = second_order_zoh(spec.resonance_scale * f, spec.damping_scale * zeta,
                                  model.rate_hz)
        if n0.size > 1 and np.max(np.abs(np.roots(n0))) >= 1.0:
            notes.append(f"the {f:g} Hz mode's sampled zero is outside the unit circle at "
                         f"{model.rate_hz:g} Hz: its shift is not modelled")
        else:
            a2 = np.convolve(np.convolve(a, d1), n0)
            b2 = np.convolve(np.convolve(b, n1), d0)
            out.append(Member(f"resonance {spec.resonance_scale * f:.4g} Hz, ζ "
                              f"{spec.damping_scale * zeta:.3g}", a2 / a2[0], b2 / a2[0],
                              noise_um))
    return out, notes


def pid_args(gains: np.ndarray, n: float) -> tuple[float, float, float, float]:
    """(kp, ki, kd, N) from the tuner's gain vector (kd absent: 0)."""
    kd = float(gains[2]) if gains.size > 2 else 0.0
    return float(gains[0]), float(gains[1]), kd, n


def member_radius(gains: np.ndarray, member: Member, rate_hz: float, n: float = 10.0) -> float:
    """The largest closed-loop pole modulus of the PID ``gains`` on ``member``."""
    nc, dc = pid_polynomials(*pid_args(gains, n), rate_hz)
    return closed_loop_radius(member.a, member.b, nc, dc)


def pid_response(gains: np.ndarray, rate_hz: float, n: float = 10.0) -> np.ndarray:
    """The PID's Nc/Dc on `workbench.tuning.margins.GRID`."""
    return response(*pid_polynomials(*pid_args(gains, n), rate_hz))


def member_modulus(gains: np.ndarray, member: Member, rate_hz: float, n: float = 10.0, *,
                   controller: np.ndarray | None = None) -> float:
    """min|1 + L| of the PID ``gains`` on ``member`` (``controller``: its response, if known)."""
    c = pid_response(gains, rate_hz, n) if controller is None else controller
    return float(np.min(np.abs(1.0 + c * member.response)))


def nominal_margins(gains: np.ndarray, member: Member, rate_hz: float, n: float = 10.0, *,
                    controller: np.ndarray | None = None):
    """`workbench.tuning.margins.Margins` of the PID ``gains`` on ``member``."""
    nc, dc = pid_polynomials(*pid_args(gains, n), rate_hz)
    return margins(member.a, member.b, nc, dc, rate_hz, plant=member.response,
                   controller=controller)


def member_iae(gains: np.ndarray, member: Member, aimed: np.ndarray, settle_n: int,
               rate_hz: float, seed: int, n: float = 10.0) -> float:
    """IAE [um·s] of the PID ``gains`` tracking ``aimed`` (the reference at the readings'
    instants [um], settling included) on ``member``, scored on its noise-free output after
    ``settle_n`` samples; the PID is `workbench.control.pid.PidController`'s algorithm without
    saturation, in deviation from the first reference value."""
    kp, ki, kd, nf = pid_args(gains, n)
    noise = np.random.default_rng(seed).standard_normal(aimed.size) * member.noise_um
    return float(_pid_arx_iae(member.a, member.b, kp, ki, kd, nf, 1.0 / rate_hz,
                              aimed - aimed[0], noise, settle_n))


@numba.njit(cache=True)
def _pid_arx_iae(a, b, kp, ki, kd, nf, ts, r, noise, settle_n):
    """The PID (`PidController.step`, unsaturated) on A(q) y = B(q) u; Σ|r − y|·Ts."""
    tf = kd / (kp * nf) if kd > 0.0 and kp > 0.0 else 0.0
    af = tf / (tf + ts)
    na, nb = a.size, b.size
    yh = np.zeros(na)  # y(k−1), y(k−2), …  (index 0 unused)
    uh = np.zeros(nb)  # u(k), u(k−1), …
    integ, d, r_prev, y_prev, meas, iae = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    for k in range(r.size):
        e = r_prev - meas
        r_prev = r[k]
        d = af * d - kd * (1.0 - af) * (meas - y_prev) / ts
        y_prev = meas
        u = kp * e + integ + d
        integ += ki * ts * e
        for j in range(nb - 1, 0, -1):
            uh[j] = uh[j - 1]
        uh[0] = u
        y = 0.0
        for j in range(nb):
            y += b[j] * uh[j]
        for i in range(1, na):
            y -= a[i] * yh[i]
        for i in range(na - 1, 1, -1):
            yh[i] = yh[i - 1]
        if na > 1:
            yh[1] = y
        meas = y + noise[k]
        if k >= settle_n:
            iae += abs(r[k] - y) * ts
        if not np.isfinite(y) or abs(y) > 1e12:
            return np.inf
    return iae


class PerturbedTwin(SteppedPlant):
    """A twin with the ensemble's perturbations applied to its reading, for tuners of
    controllers that are not linear filters (the IFTSMC's): the reading's deviation from rest
    scaled by ``gain``, passed through the filter ``num``/``den`` (powers of q⁻¹, unit DC gain;
    a shifted resonance) and delayed by ``delay`` periods. Shape: one plant, stepped."""

    def __init__(self, plant, *, gain: float = 1.0, delay: int = 0,
                 num: np.ndarray | None = None, den: np.ndarray | None = None, name: str = ""):
        self.plant, self.gain, self.delay = plant, float(gain), int(delay)
        self.num = np.array([1.0]) if num is None else np.asarray(num, dtype=np.float64)
        self.den = np.array([1.0]) if den is None else np.asarray(den, dtype=np.float64)
        self.info = dataclasses.replace(plant.info, name=f"{plant.info.name} ({name})")

    def reset(self, seed=None):
        rest = self.plant.reset(seed)
        self.rest_y = rest.displacement_um
        self.x = np.zeros(self.num.size)  # filter input history (deviations), newest first
        self.f = np.zeros(self.den.size)  # filter output history
        self.past = [0.0] * (self.delay + 1)
        return rest

    def step(self, command_v):
        s = self.plant.step(command_v)
        self.x = np.concatenate([[self.gain * (s.displacement_um - self.rest_y)], self.x[:-1]])
        out = (float(self.num @ self.x) - float(self.den[1:] @ self.f[:-1])) / self.den[0]
        self.f = np.concatenate([[out], self.f[:-1]])
        self.past = [out] + self.past[:-1]
        return s._replace(displacement_um=self.rest_y + self.past[self.delay])

    def close(self):
        self.plant.close()


def perturbed_twins(make_twin, spec: EnsembleSpec = EnsembleSpec(), *,
                    resonance: tuple[float, float] | None = None) -> list:
    """Factories of the ensemble's members as nonlinear twins (`PerturbedTwin` around
    ``make_twin()``): the nominal one, each gain, each extra delay and the shifted resonance
    (where ``resonance`` = (f [Hz], ζ) is declared) — what a tuner of a nonlinear controller
    scores a candidate's worst IAE on. Returns [(name, factory)]."""
    rate = make_twin().info.rate_hz
    out = [("nominal", make_twin)]
    out += [(f"gain ×{g:g}", lambda g=g: PerturbedTwin(make_twin(), gain=g, name=f"×{g:g}"))
            for g in spec.gains]
    out += [(f"+{d} delay", lambda d=d: PerturbedTwin(make_twin(), delay=d, name=f"+{d}"))
            for d in spec.delays]
    if resonance is not None:
        f, zeta = resonance
        n0, d0 = second_order_zoh(f, zeta, rate)
        n1, d1 = second_order_zoh(spec.resonance_scale * f, spec.damping_scale * zeta, rate)
        num, den = np.convolve(n1, d0), np.convolve(d1, n0)
        out.append(("resonance", lambda: PerturbedTwin(make_twin(), num=num, den=den,
                                                       name="resonance shifted")))
    return out
