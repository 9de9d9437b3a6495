"""NMPC solved by Levenberg–Marquardt (`001_…` §III, eq. 11–13, Algorithm 2).

Each period: take in the measurement, predict N2 samples through the NARMAX model from the
state (eq. 12; which state, below), minimise J(U) = Σ_{N1..N2} e² + ρ Σ Δu² (eq. 11) over
U = [Δu(k) … Δu(k+Nu−1)] with Algorithm 2 (true Hessian, Cholesky check with λ ← 4λ, gain
ratio updates, at most ``max_iter`` iterations), apply u(k) = u(k−1) + Δu(k). The solution is
shifted one period to warm-start the next step, and λ carries over.

Units of the criterion — a decision the paper leaves open: e and Δu are taken in the model's
normalised coordinates (e/y_std, Δu/u_std, the network's own inputs). A Δu penalty leaves a
standing error while tracking a moving reference (which needs Δu ≠ 0), proportional to ρ and
the reference's speed; the paper's ρ = 50 in these units costs tens of nm at 10 Hz on `p753`,
so the default is ρ = 0.05 (``--set rho=50`` gives the paper's number). Nu, not given in the
paper, defaults to N2.

State, a decision the paper leaves open as well. ``state = "measured"`` runs eq. 12's predictor
forward from the measured lags, as printed. Every sample's sensor noise then enters the
prediction a second time through the lags, and the loop, which places the next sample where
the reference is, copies it onto the stage: on `p753` (0.5 nm RMS noise) the measured error at
10 Hz is 0.79 nm, of which 0.70 nm is broadband, against 0.52 nm of noise. ``state = "filtered"``
starts the predictor from an estimate instead: an α–β filter around the model's own one-step
prediction, with a bias term, whose gain is set from the innovations and the sensor's noise
``noise_um`` (`nmpc_filter` has the equations). It needs the noise level, which the
simulators declare; ``state = "auto"``, the default, is ``filtered`` when the noise is known
(the plant declares it, or ``noise_um`` is given) and ``measured`` otherwise. On `p753` it
tracks 1, 10 and 50 Hz sines to 0.54, 0.62 and 1.35 nm, against 0.69, 0.79 and 1.84 nm from
the measured state, and hands over to the measurement where the model errs by far more than
the noise (100 and 200 Hz: 2.7 and 10.4 nm, as measured).

With ``state = "model"`` the predictor runs from the model's own state, driven by the commands
actually applied, and the filtered output disturbance d(k) = α d(k−1) + (1 − α)(y(k−1) − ŷ(k−1))
shifts the whole horizon — the independent-model (IMC) form of offset-free MPC. Unmodelled fast
dynamics then reach the plan only through d, low-passed, instead of through every lag of the
regressor: on `p753` with the unloaded model, ``state=model, disturbance_pole=0.9, rho=5``
tracks a 10 Hz sine to 9.2 nm with no payload and with 760 g alike (Table V's robustness, and
about Table IV's 8.7 nm), where the measured state reaches 0.8 nm unloaded but 2.4 µm with
260 g.

Aim. A reading with latency L measured the stage at t − L; the predictor's targets are then
r(t_{k+j} − L), the reference at the instants the predicted readings measure
(`workbench.control.aim.shift_preview`, inside the kernel's period), so that the *stage* follows r.
Aimed at r(t_{k+j}) instead, the late reading follows r and the stage runs L ahead of it: on
`p753` (L = 15.9 µs) at 10 Hz that was 0.70 nm on the reading and 3.05 nm on the stage.

Algorithm 2's stopping threshold ε is taken relative to J, since J's scale follows ρ and the
units: |ΔJ| < 10⁻⁴·J. Iterations past that change nothing measurable (on `p753`: the same RMS
to 0.02 nm at 10 and 50 Hz, with ρ = 0.05 and with ρ = 50) and cost 5–10 µs each.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

import numpy as np

from workbench.control.aim import StageAim
from workbench.control.base import ControllerBase, Limits, internal
from workbench.control.nmpc_filter import state_vector
from workbench.control.nmpc_kernels import control_step, pack
from workbench.models.narmax_runtime import NarmaxState
from workbench.errors import ConfigError


STATES = ("auto", "measured", "filtered", "model")
MODES = {"measured": 0.0, "model": 1.0, "filtered": 2.0}


@dataclass(frozen=True)
class NmpcConfig:
    """Settings of the NMPC-LM (`001_…` Algorithm 2): the prediction window N1…N2 [samples],
    the control horizon Nu, the move penalty ρ (eq. 8), the LM iterations, tolerance ε and
    initial damping λ₀, the state estimate (``measured``, ``filtered``, ``model``, ``auto``), its
    noise [µm] and innovation window [samples], and whether the readings aim the stage
    (``stage``: each reading's target is r at its instant) or r(k) (``reading``)."""

    n1: int = 1
    n2: int = 7
    nu: int = 7
    rho: float = 0.05
    max_iter: int = 5
    eps: float = 1e-4  # stop when |ΔJ| < eps·J (Algorithm 2's ε, relative)
    lam0: float = 1e-3
    state: str = "auto"  # "measured" (eq. 12), "filtered", "model" (independent model), "auto"
    disturbance_pole: float = 0.0  # α of the "model" state's disturbance filter, 0 ≤ α < 1
    noise_um: float | None = None  # "filtered": the sensor's noise RMS (default: the plant's)
    innovation_window: int = 300  # "filtered": samples the innovations' mean square averages
    aim: str = "stage"  # "stage": the readings' targets are r at their instants; "reading": r(k)

    def __post_init__(self) -> None:
        if not (1 <= self.n1 <= self.n2 and 1 <= self.nu <= self.n2 <= 64):
            raise ConfigError(f"NMPC needs 1 ≤ N1 ≤ N2 ≤ 64 and 1 ≤ Nu ≤ N2 (got N1={self.n1}, "
                              f"N2={self.n2}, Nu={self.nu})")
        if self.state not in STATES:
            raise ConfigError(f"NMPC state is one of {', '.join(STATES)}; got {self.state!r}")
        if self.noise_um is not None and not (self.noise_um > 0 and math.isfinite(self.noise_um)):
            raise ConfigError(f"NMPC noise_um is the sensor's noise RMS in µm, > 0; got "
                              f"{self.noise_um}")
        if self.state == "filtered" and self.noise_um is None:
            raise ConfigError("NMPC state=filtered needs the sensor's noise level: this plant "
                              "does not declare one, so give it, e.g. --set noise_um=0.0005")
        if self.innovation_window < 1:
            raise ConfigError(f"NMPC innovation_window is a number of samples ≥ 1, got "
                              f"{self.innovation_window}")
        if self.aim not in ("stage", "reading"):
            raise ConfigError(f"NMPC aim is stage (the stage follows r through the reading's "
                              f"latency) or reading (the reading follows r); got {self.aim!r}")
        if not 0.0 <= self.disturbance_pole < 1.0:
            raise ConfigError(f"NMPC disturbance_pole must be in [0, 1), got "
                              f"{self.disturbance_pole}")
        if not (self.rho >= 0 and math.isfinite(self.rho)) or self.max_iter < 1:
            raise ConfigError(f"NMPC needs ρ ≥ 0 and max_iter ≥ 1 (got {self.rho}, "
                              f"{self.max_iter})")


CHANNELS = (
    internal("cost", "", "criterion J at the applied solution (eq. 11, normalised)"),
    internal("iterations", "", "Levenberg–Marquardt iterations this step (Algorithm 2)"),
    internal("damping", "", "λ after this step"),
    internal("cholesky_failures", "", "factorisations that failed (λ ← 4λ)"),
    internal("predicted", "um", "model's prediction ŷ(k) of the sample this command produces"),
    internal("predicted_end", "um", "prediction at the horizon's end ŷ(k+N2−1)"),
    internal("disturbance", "um", "output disturbance added over the horizon: state = model, "
             "d = y − ŷ filtered; state = filtered, the model's one-step bias; else 0"),
    internal("filter_gain", "", "state = filtered: the estimate's gain α on the innovation "
             "(1 = the measurement itself)"),
)


def horizon_channels(n2: int):
    """The whole predicted horizon at every step, one channel per lead: ``horizon_j`` = ŷ(k+j)."""
    return tuple(internal(f"horizon_{j}", "um", f"predicted ŷ(k+{j}) at step k")
                 for j in range(n2))


class NmpcController(ControllerBase):
    """The NARMAX-model predictive controller, one Levenberg–Marquardt solve per period.

    Parameters
    ----------
    model : NarmaxModel
        The identified model (its numba runtime predicts and differentiates the horizon).
    limits : Limits
        The command range [V] and slew limit.
    config : NmpcConfig
        Horizons, penalty, solver and state settings.
    latency_periods : float
        The reading's latency in control periods (used with ``aim = "stage"``).
    """

    name = "nmpc"

    def __init__(self, model, limits: Limits, config: NmpcConfig = NmpcConfig(), *,
                 latency_periods: float = 0.0):
        self.aim = StageAim(latency_periods if config.aim == "stage" else 0.0)
        if config.state == "auto":
            config = replace(config, state="measured" if config.noise_um is None else "filtered")
        self.config = config
        self.limits = limits
        self.state = NarmaxState(model)
        self.preview = config.n2
        self.U = np.zeros(config.nu)
        self.lam = config.lam0
        self.yhat = np.zeros(config.n2)
        self.out = np.zeros(5)
        self.R = np.zeros(config.n2)
        self.channels = CHANNELS + horizon_channels(config.n2)
        self.internals = {c.name[4:]: 0.0 for c in self.channels}
        self._keys = list(self.internals)  # `control_step` writes them in this order
        self._values = np.zeros(len(self._keys))
        # the samples before the preview that aiming the stage keeps (updated in place by
        # `StageAim.reset` and the kernel); none when the readings are not late
        self._aim_past = self.aim.past if self.aim.active else np.empty(0)
        st = self.state
        self._ints, self._floats = pack(st, config.n1 - 1, config.max_iter, config.rho,
                                        config.eps, 1e12)
        self._sf = np.array([st.s.y_mean, st.s.y_std, st.den, limits.lo, limits.hi,
                             limits.slew_per_step], dtype=np.float64)

    def reset(self, *, measurement: float, command: float) -> None:
        self.state.reset(measurement, command)
        self.U[:] = 0.0
        self.lam = self.config.lam0
        self.u = command
        self.aim.reset(measurement)
        c = self.config
        self._dist = state_vector(MODES[c.state], self.state.normalise(measurement),
                                  pole=c.disturbance_pole,
                                  noise=(c.noise_um or 0.0) / self.state.s.y_std,
                                  window=c.innovation_window)

    def step(self, *, reference, measurement: float) -> float:
        st, o = self.state, self.out
        o[2] = self.lam
        u = control_step(st.theta, st.Wh, st.ca, st.creep, self._ints, self._floats, self._sf,
                         st.hist, st.z, st.upast, reference, self._aim_past, self.aim.f, self.R,
                         self.U, self.yhat, o, float(measurement), self.u, self._dist,
                         self._values)
        self.lam = min(max(float(o[2]), 1e-9), 1e6)
        self.u = u
        self.internals.update(zip(self._keys, self._values.tolist()))
        return u

    @property
    def horizon(self) -> np.ndarray:
        """The last predicted horizon ŷ(k … k+N2−1) [um]."""
        return self.state.denormalise(self.yhat)

    def describe(self) -> dict:
        return {"controller": self.name, "config": asdict(self.config),
                "latency_periods": self.aim.latency,
                "model": getattr(self.state.model, "artifact", {}).get("dataset", {}).get("id")}
