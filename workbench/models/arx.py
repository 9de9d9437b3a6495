"""Linear ARX baseline (scikit-learn least squares) with the NARMAX lag convention:
``y(k) = Σ a_i y(k−i) + Σ b_j u(k−nk−j) + c``, i = 1…na, j = 0…nb (`001_…` eq. 2 made
linear). Every table compares the neural models against it."""

from __future__ import annotations

import warnings
from dataclasses import asdict, dataclass, field

import numba
import numpy as np

from workbench.datasets import lagged, narx_terms
from workbench.errors import ConfigError


@dataclass(frozen=True)
class ArxConfig:
    """ARX structure: ``na`` output lags, ``nb`` input lags beyond the delay ``nk`` (all in
    samples; nb + 1 input terms), and the input and output column names."""

    na: int = 3
    nb: int = 2
    nk: int = 0
    input: str = "command"
    output: str = "displacement"

    def __post_init__(self) -> None:
        if self.na < 0 or self.nb < 0 or self.nk < 0:
            raise ConfigError(f"ARX lags must be ≥ 0, got {self}")

    @property
    def roles(self) -> tuple[str, str]:
        """(input column, output column)."""
        return self.input, self.output

    @property
    def span(self) -> int:
        """Samples of history a prediction needs (first predictable index)."""
        return max(self.na, self.nk + self.nb)


@numba.njit(cache=True)
def _simulate(a, b, c, nk, u, y):
    na, nb1 = a.size, b.size
    start = max(na, nk + nb1 - 1)
    for k in range(start, u.size):
        acc = c
        for i in range(na):
            acc += a[i] * y[k - 1 - i]
        for j in range(nb1):
            acc += b[j] * u[k - nk - j]
        y[k] = acc
    return y


@dataclass
class ArxModel:
    """An identified ARX model (module docstring); commands u (n,) and outputs y (n,) in the
    record's units.

    Attributes
    ----------
    config : ArxConfig
        Its lags.
    a : ndarray, shape (na,)
        Output coefficients a_1 … a_na (dimensionless).
    b : ndarray, shape (nb + 1,)
        Input coefficients b_0 … b_nb, output unit per input unit (µm/V).
    c : float
        Offset, in the output's unit (µm).
    rate_hz : float
        The sample rate it was identified at, Hz.
    """

    config: ArxConfig
    a: np.ndarray = field(repr=False)
    b: np.ndarray = field(repr=False)
    c: float = 0.0
    rate_hz: float = 0.0
    family: str = "arx"

    @classmethod
    def fit(cls, *, config: ArxConfig, segments: list[tuple[np.ndarray, np.ndarray]],
            rate_hz: float) -> ArxModel:
        """Least squares over every segment's rows (no row spans two segments); warns when
        the model is unstable (`spectral_radius` ≥ 1).

        Parameters
        ----------
        config : ArxConfig
            The lags.
        segments : list of (u, y)
            Each a pair of (n_i,) arrays: commands (V) and outputs (µm), one contiguous record.
        rate_hz : float
            Their sample rate, Hz (recorded, not used by the fit).
        """
        from sklearn.linear_model import LinearRegression  # 0.5 s to import: fitting only

        terms = [("y", 0)] + narx_terms(output="y", inputs=["u"], na=config.na, nb=config.nb,
                                        nk=config.nk)
        rows = [lagged({"u": u, "y": y}, terms) for u, y in segments]
        rows = np.concatenate([r for r in rows if r.size])
        reg = LinearRegression().fit(rows[:, 1:], rows[:, 0])
        coef = reg.coef_
        model = cls(config, coef[:config.na].copy(), coef[config.na:].copy(),
                    float(reg.intercept_), rate_hz)
        radius = model.spectral_radius()
        if radius >= 1.0:
            warnings.warn(f"the identified ARX model is unstable (a pole at |z| = {radius:.4f}); "
                          "its free run will diverge — the data may not be persistently "
                          "exciting (a few sines are not; use a multisine or APRBS)",
                          stacklevel=2)
        return model

    def spectral_radius(self) -> float:
        """Largest pole magnitude of 1 − Σ a_i z^{−i} (free-run stability)."""
        if self.a.size == 0:
            return 0.0
        return float(np.max(np.abs(np.roots(np.concatenate([[1.0], -self.a])))))

    def simulate(self, u: np.ndarray, *, y_init: np.ndarray) -> np.ndarray:
        """Free run from the first ``span`` outputs of ``y_init``.

        Parameters
        ----------
        u : ndarray, shape (n,)
            Commands, in the input's unit (V).
        y_init : ndarray, shape (≥ span,)
            Measured outputs (µm) whose first ``span`` start the run.

        Returns
        -------
        ndarray, shape (n,)
            Outputs in the output's unit (µm); the first ``span`` are ``y_init``'s.
        """
        u = np.ascontiguousarray(u, dtype=np.float64)
        y = np.zeros(u.size)
        span = self.config.span
        y[:span] = y_init[:span]
        return _simulate(self.a, self.b, self.c, self.config.nk, u, y)

    def predict(self, u: np.ndarray, y: np.ndarray, *, steps_ahead: int = 1) -> np.ndarray:
        """One-step-ahead predictions from measured history.

        Parameters
        ----------
        u : ndarray, shape (n,)
            Commands in the record's input unit (V for ``command``).
        y : ndarray, shape (n,)
            Measured outputs in the record's output unit (µm for ``displacement``).
        steps_ahead : int
            Must be 1.

        Returns
        -------
        ndarray, shape (n,)
            ŷ(k) from y(k−1…) and u(k−nk…) for every k ≥ span (µm); earlier samples are
            ``y``'s.
        """
        if steps_ahead != 1:
            raise ConfigError("ARX predicts one step ahead here; use simulate() for a free run")
        terms = narx_terms(output="y", inputs=["u"], na=self.config.na, nb=self.config.nb,
                           nk=self.config.nk)
        rows = lagged({"u": np.asarray(u, float), "y": np.asarray(y, float)}, terms)
        out = np.asarray(y, dtype=np.float64).copy()
        out[out.size - rows.shape[0]:] = rows @ np.concatenate([self.a, self.b]) + self.c
        return out

    def describe(self) -> dict:
        """JSON-ready summary: family, config, rate (Hz), spectral radius, coefficients."""
        return {"family": self.family, "config": asdict(self.config), "rate_hz": self.rate_hz,
                "spectral_radius": self.spectral_radius(),
                "a": self.a.tolist(), "b": self.b.tolist(), "c": self.c}
