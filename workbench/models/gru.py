"""GRU model (`003_…` §2.5): input layer, GRU layer, fully connected layer, regression output.

As a forward model it maps command → displacement; with ``inverse=True`` displacement →
command, the feedforward u_ann of the IFTSMC controller. The input layer carries the signal
and its increment and increment magnitude (normalised): rate-independent hysteresis turns on
the sign of the increment, which a GRU otherwise resolves poorly for slow signals.

`GruModel` runs the fast numba path (float64, identical to torch to rounding);
`workbench.training.torch_models.TorchGru` is the trainable twin.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numba
import numpy as np

from workbench.errors import ConfigError


@dataclass(frozen=True)
class GruConfig:
    """A one-layer GRU of ``hidden`` units; ``inverse``: displacement → command (`003_…`'s
    u_ann) rather than command → displacement."""

    hidden: int = 32
    inverse: bool = False

    def __post_init__(self) -> None:
        if self.hidden < 1:
            raise ConfigError(f"hidden must be ≥ 1, got {self.hidden}")

    @property
    def span(self) -> int:
        return 0  # no lags: a GRU is scored from its first sample

    @property
    def roles(self) -> tuple[str, str]:
        """(input column, output column)."""
        return ("displacement", "command") if self.inverse else ("command", "displacement")


@dataclass(frozen=True)
class GruScales:
    """Normalisation of a GRU's input x (mean, std, and the std of its per-sample increment)
    and output y (mean, std), in the columns' units (V or µm)."""

    x_mean: float
    x_std: float
    dx_std: float
    y_mean: float
    y_std: float

    @classmethod
    def fit(cls, x: np.ndarray, y: np.ndarray) -> GruScales:
        """The scales of the training data.

        Parameters
        ----------
        x, y : ndarray, shape (n,)
            Input and output columns, in their units (V or µm).
        """
        values = (float(x.mean()), float(x.std()), float(np.diff(x).std()), float(y.mean()),
                  float(y.std()))
        if not (values[1] > 0 and values[2] > 0 and values[4] > 0):
            raise ConfigError("the training data does not vary; a GRU cannot be identified")
        return cls(*values)


def features(x: np.ndarray, s: GruScales) -> np.ndarray:
    """Shape: x (n,) -> (n, 3): value, increment, |increment| (normalised)."""
    d = np.diff(x, prepend=x[0]) / s.dx_std
    return np.ascontiguousarray(np.stack([(x - s.x_mean) / s.x_std, d, np.abs(d)], axis=1))


@numba.njit(cache=True)
def run_gru(W_ih, W_hh, b_ih, b_hh, w_fc, b_fc, X, h):
    """torch.nn.GRU equations (gates r, z, n in that order), then the linear output.

    Shapes: W_ih (3H, n_in), W_hh (3H, H), b_ih, b_hh (3H,), w_fc (H,), X (n, n_in) normalised
    inputs, h (H,) the state, updated in place -> (n,) normalised outputs."""
    H = h.size
    n = X.shape[0]
    out = np.empty(n)
    gi = np.empty(3 * H)
    gh = np.empty(3 * H)
    for k in range(n):
        for i in range(3 * H):
            a = b_ih[i]
            for m in range(X.shape[1]):
                a += W_ih[i, m] * X[k, m]
            gi[i] = a
            c = b_hh[i]
            for m in range(H):
                c += W_hh[i, m] * h[m]
            gh[i] = c
        acc = b_fc
        for j in range(H):
            r = 1.0 / (1.0 + np.exp(-(gi[j] + gh[j])))
            zg = 1.0 / (1.0 + np.exp(-(gi[H + j] + gh[H + j])))
            cand = np.tanh(gi[2 * H + j] + r * gh[2 * H + j])
            h[j] = (1.0 - zg) * cand + zg * h[j]
        for j in range(H):
            acc += w_fc[j] * h[j]
        out[k] = acc
    return out


@dataclass
class GruModel:
    """A trained GRU, torch-free: ``weights`` are torch.nn.GRU's and the linear output's
    arrays by their state-dict names; ``rate_hz`` the rate it was identified at."""

    config: GruConfig
    scales: GruScales
    rate_hz: float
    weights: dict[str, np.ndarray] = field(repr=False)
    family: str = "gru"
    second_order: dict | None = None  # inverse models: eq. 9's m/d, b/d, k/d for the IFTSMC

    def kernel_weights(self) -> tuple:
        """(W_ih, W_hh, b_ih, b_hh, w_fc, b_fc): `run_gru`'s weight arguments."""
        w = self.weights
        return (w["gru.weight_ih_l0"], w["gru.weight_hh_l0"], w["gru.bias_ih_l0"],
                w["gru.bias_hh_l0"], w["fc.weight"][0], float(w["fc.bias"][0]))

    def simulate(self, x: np.ndarray, *, y_init: np.ndarray | None = None) -> np.ndarray:
        """Run the sequence ``x`` (the input role) from a zero state; ``y_init`` is unused
        (a GRU carries no output feedback) and accepted for a uniform interface.
        Shape: x (n,) -> (n,)."""
        X = features(np.ascontiguousarray(x, dtype=np.float64), self.scales)
        h = np.zeros(self.config.hidden)
        out = run_gru(*self.kernel_weights(), X, h)
        return out * self.scales.y_std + self.scales.y_mean

    def predict(self, x: np.ndarray, y: np.ndarray, *, steps_ahead: int = 1) -> np.ndarray:
        """A GRU has no output feedback: its k-step prediction is its simulation.

        Parameters
        ----------
        x : ndarray, shape (n,)
            The input column (a command [V], or a displacement [µm] for an inverse model).
        y : ndarray, shape (n,)
            The measured output; unused.
        steps_ahead : int
            Unused.

        Returns
        -------
        ndarray, shape (n,)
            ``simulate(x)``.
        """
        return self.simulate(x)

    def describe(self) -> dict:
        doc = {"family": self.family, "config": asdict(self.config),
               "scales": asdict(self.scales), "rate_hz": self.rate_hz,
               "inputs": [self.config.roles[0]], "output": self.config.roles[1]}
        if self.second_order is not None:
            doc["second_order"] = self.second_order
        return doc
