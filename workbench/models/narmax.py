"""NARMAX MLP (`001_…` eq. 3–6, `004_…` eq. 2): the model and its fast free-run.

`NarmaxModel` holds numpy parameters and runs through the numba kernels (simulation,
one-step prediction; a controller's state and horizon in `narmax_runtime`), torch-free;
`workbench.training.torch_models.TorchNarmax` is the same function in torch, for Adam training
with backpropagation through time and as the reference the fast path is tested against. See `workbench.models.features` for the two regressor forms.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from workbench.errors import ConfigError
from workbench.models import narmax_kernels as NK
from workbench.models.features import Lags, Scales


@dataclass(frozen=True)
class NarmaxConfig:
    """NARMAX structure: ``na`` output lags, ``nb`` input lags beyond the delay ``nk`` (all
    in samples, `Lags`), ``hidden`` tanh neurons, the regressor ``form``, the time constants
    of the output creep bank (s), and the input and output column names."""

    na: int = 3
    nb: int = 2
    nk: int = 0
    hidden: int = 10
    form: str = "hysteretic"
    creep_taus_s: tuple[float, ...] = (0.1, 1.0, 10.0)  # output creep bank; () for none
    input: str = "command"
    output: str = "displacement"

    @property
    def roles(self) -> tuple[str, str]:
        """(input column, output column)."""
        return self.input, self.output

    def lags(self) -> Lags:
        """The lag window (`Lags`) of these lags and form."""
        return Lags(self.na, self.nb, self.nk, self.form)

    def __post_init__(self) -> None:
        self.lags()
        if self.hidden < 1:
            raise ConfigError(f"hidden must be ≥ 1, got {self.hidden}")
        if any(not (math.isfinite(t) and t > 0) for t in self.creep_taus_s):
            raise ConfigError(f"creep time constants must be positive seconds: {self.creep_taus_s}")
        if self.creep_taus_s and self.na < 1:
            raise ConfigError("a creep bank needs na ≥ 1; pass --creep none with na = 0")


@dataclass
class NarmaxModel:
    """Shape conventions: commands u (n,) and outputs y (n,) in the record's units.

    Attributes
    ----------
    config : NarmaxConfig
        The structure.
    scales : Scales
        The normalisation (means and standard deviations in V and µm).
    rate_hz : float
        The sample rate it was identified at, Hz (sets the creep poles).
    theta : ndarray, shape (n_params,)
        W (hidden, d) row-major, b (hidden,), v (hidden,), c, then one gain per creep time
        constant (`n_params`); in normalised units.
    """

    config: NarmaxConfig
    scales: Scales
    rate_hz: float
    theta: np.ndarray = field(repr=False)
    family: str = "narmax"

    # -- structure ------------------------------------------------------------------------
    @property
    def lags(self) -> Lags:
        """The config's lag window."""
        return self.config.lags()

    @property
    def n_params(self) -> int:
        """Length of ``theta``."""
        return n_params(self.config)

    def kernel_args(self) -> tuple:
        """The structure arguments of the `narmax_kernels` calls, in their order: H, D, na,
        A (na, na), the increment flag, the hysteretic flag, the static columns, the output
        scale and the creep poles (n_creep,)."""
        c, lags = self.config, self.lags
        hysteretic, incremental = c.form == "hysteretic", lags.incremental
        return (c.hidden, lags.width, c.na, lags.output_map(self.scales),
                1.0 if incremental else 0.0, hysteretic, lags.static_columns(),
                self.scales.dy_std / self.scales.y_std if incremental else 1.0,
                creep_poles(c.creep_taus_s, self.rate_hz))

    @property
    def creep_gains(self) -> np.ndarray:
        """The creep bank's gains, shape (n_creep,), normalised units (a view of ``theta``)."""
        return self.theta[self.theta.size - len(self.config.creep_taus_s):]

    # -- inference ------------------------------------------------------------------------
    def simulate(self, u: np.ndarray, *, y_init: np.ndarray) -> np.ndarray:
        """Free run: the first na outputs are taken from ``y_init`` (measured), the rest are
        the model's own; the record is taken to start settled (at rest). Shape: u (n,),
        y_init (≥ na,) -> (n,).

        Parameters
        ----------
        u : ndarray, shape (n,)
            Commands in the record's input unit (V), n > na.
        y_init : ndarray, shape (≥ na,)
            Measured outputs (µm); the first na start the run.

        Returns
        -------
        ndarray, shape (n,)
            Outputs in the output's unit (µm); the first na are ``y_init``'s.
        """
        u = np.ascontiguousarray(u, dtype=np.float64)
        na, n = self.config.na, u.size
        if n <= na:
            raise ConfigError(f"a free run needs more than {na} samples, got {n}")
        s = self.scales
        y0 = (np.asarray(y_init[:na], dtype=np.float64) - s.y_mean) / s.y_std
        Y = np.zeros(n)
        Y[:na] = y0
        ca = self.kernel_args()[-1]
        Z = NK.creep_states(np.ascontiguousarray(Y[:na]), self.creep_gains, ca,
                            np.full(ca.size, Y[0]))
        Z = np.concatenate([Z, np.zeros((n - na, Z.shape[1]))])
        out = np.empty(n - na)
        NK.simulate(self.theta, *self.kernel_args(), self.lags.exogenous(u, s), Y, Z,
                    np.zeros(1, np.int64), n, False, out, np.empty((1, 1)))
        return np.concatenate([np.asarray(y_init[:na], dtype=np.float64),
                               out * s.y_std + s.y_mean])

    def predict(self, u: np.ndarray, y: np.ndarray, *, steps_ahead: int = 1) -> np.ndarray:
        """k-step-ahead predictions from measured history.

        Parameters
        ----------
        u : ndarray, shape (n,)
            Commands in the record's input unit (V for ``command``).
        y : ndarray, shape (n,)
            Measured outputs in the record's output unit (µm for ``displacement``).
        steps_ahead : int
            k ≥ 1: each prediction runs the model k steps from measured outputs.

        Returns
        -------
        ndarray, shape (n,)
            ŷ(j) predicted from y up to j − k, for j ≥ na + k − 1 (µm); the first
            na + k − 1 samples are ``y``'s.
        """
        if steps_ahead < 1:
            raise ConfigError("steps_ahead must be ≥ 1 (use simulate() for a free run)")
        u = np.ascontiguousarray(u, dtype=np.float64)
        y = np.ascontiguousarray(y, dtype=np.float64)
        s, na = self.scales, self.config.na
        L = na + steps_ahead
        if u.size < L:
            raise ConfigError(f"need at least {L} samples")
        Yn = (y - s.y_mean) / s.y_std
        ca = self.kernel_args()[-1]
        Z = NK.creep_states(Yn, self.creep_gains, ca, np.full(ca.size, Yn[0]))
        starts = np.arange(0, u.size - L + 1, dtype=np.int64)
        out = np.empty(starts.size * steps_ahead)
        NK.simulate(self.theta, *self.kernel_args(), self.lags.exogenous(u, s), Yn, Z, starts,
                    L, False, out, np.empty((1, 1)))
        pred = y.copy()
        pred[L - 1:] = out.reshape(-1, steps_ahead)[:, -1] * s.y_std + s.y_mean
        return pred

    def describe(self) -> dict:
        """JSON-ready summary: family, config, scales, rate (Hz), creep gains, parameters."""
        return {"family": self.family, "config": asdict(self.config),
                "scales": self.scales.as_dict(), "rate_hz": self.rate_hz,
                "creep_gains": self.creep_gains.tolist(), "parameters": self.n_params}


def n_params(config: NarmaxConfig) -> int:
    """Length of θ: hidden·d input weights, hidden biases, hidden output weights, one output
    bias and one gain per creep time constant (d = `Lags.width`)."""
    d = config.lags().width
    return config.hidden * d + 2 * config.hidden + 1 + len(config.creep_taus_s)


def creep_poles(taus_s: tuple[float, ...], rate_hz: float) -> np.ndarray:
    """Discrete poles exp(−1 / (τ·f_s)) of the creep bank's first-order stages.

    Parameters
    ----------
    taus_s : tuple of float
        Time constants τ, s.
    rate_hz : float
        Sample rate f_s, Hz.

    Returns
    -------
    ndarray, shape (len(taus_s),)
        The poles, in (0, 1).
    """
    return np.exp(-1.0 / (np.asarray(taus_s, dtype=np.float64) * rate_hz)) if taus_s else \
        np.zeros(0)


def initial_theta(config: NarmaxConfig, seed: int) -> np.ndarray:
    """Small random weights (Nguyen–Widrow-like scale), zero output and creep gains."""
    rng = np.random.default_rng(seed)
    d, h = config.lags().width, config.hidden
    return np.concatenate([rng.normal(0, 0.5 / np.sqrt(d), h * d), np.zeros(h),
                           rng.normal(0, 0.1, h), [0.0], np.zeros(len(config.creep_taus_s))])
