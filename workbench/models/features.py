"""Regressors of the NARMAX family, built the same way in training, simulation and control.

Two forms of the same lag window (`001_…` eq. 2):

- ``paper``: ``[y(k−1) … y(k−na), u(k−nk) … u(k−nk−nb)]``, each normalised, output y(k) —
  eq. 3–6 exactly.
- ``increment``: the same coordinates without |Δu| and without the vanishing increment — for a
  dynamic (non-hysteretic) map, whose equilibrium y = G(1)·u must stay unique.
- ``hysteretic`` (default): the same lags in increment coordinates,
  ``[y(k−1), Δy(k−1) … Δy(k−na+1), u(k−nk), Δu(k−nk) … Δu(k−nk−nb+1), |Δu|(…)]``, and the
  output as an increment of y(k−1) that vanishes when every increment does. Why:
  at 10 kHz consecutive lags are nearly equal, so the paper's coordinates are ill-conditioned
  for free-run training; rate-independent hysteresis is non-smooth in the input increment
  (β|Δu|h), which a tanh net only represents at small increments if |Δu| is an input; and every
  constant (u, y) inside a hysteresis loop is an equilibrium, which the vanishing increment
  guarantees (a free-run model otherwise drifts during any hold).

Exogenous columns (everything but the output lags) depend on the command alone, so they are
computed once per record; the output-lag coordinates are a fixed matrix ``A`` applied to the
model's own past outputs.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from workbench.errors import ConfigError

FORMS = ("hysteretic", "increment", "paper")
MAX_LAG = 256


@dataclass(frozen=True)
class Scales:
    """Normalisation: y_n = (y − y_mean)/y_std; increments by their own std.

    Attributes
    ----------
    u_mean, u_std : float
        Mean and standard deviation of the input, in its unit (V for ``command``).
    y_mean, y_std : float
        The same of the output, in its unit (µm for ``displacement``).
    du_std, dy_std : float
        Standard deviations of the one-sample increments Δu (V) and Δy (µm).
    """

    u_mean: float
    u_std: float
    y_mean: float
    y_std: float
    du_std: float
    dy_std: float

    @classmethod
    def fit(cls, u: np.ndarray, y: np.ndarray, stats: dict | None = None,
            roles: tuple[str, str] = ("command", "displacement")) -> Scales:
        """From the dataset's training statistics where given, increments from the data.

        Parameters
        ----------
        u : ndarray, shape (n,)
            Commands in the record's input unit (V for ``command``).
        y : ndarray, shape (n,)
            Measured outputs in the record's output unit (µm for ``displacement``).
        stats : dict, optional
            `DatasetVersion.statistics` (per column ``mean``, ``std``); used for the means and
            standard deviations instead of ``u`` and ``y``.
        roles : (str, str)
            The input and output columns' names in ``stats``.
        """
        inp, out = roles
        um = stats[inp]["mean"] if stats else float(u.mean())
        us = stats[inp]["std"] if stats else float(u.std())
        ym = stats[out]["mean"] if stats else float(y.mean())
        ys = stats[out]["std"] if stats else float(y.std())
        du, dy = float(np.diff(u).std()), float(np.diff(y).std())
        for name, value in (("command", us), ("displacement", ys), ("command increment", du),
                            ("displacement increment", dy)):
            if not value > 0:
                raise ConfigError(f"the training data's {name} does not vary; a model cannot "
                                  "be identified from it")
        return cls(um, us, ym, ys, du, dy)

    def as_dict(self) -> dict[str, float]:
        """The six fields by name (for an artifact's JSON)."""
        return asdict(self)


@dataclass(frozen=True)
class Lags:
    """The lag window of a NARMAX regressor and its coordinates (module docstring).

    Attributes
    ----------
    na : int
        Output lags y(k−1) … y(k−na), samples.
    nb : int
        Input lags beyond the delay: u(k−nk) … u(k−nk−nb), samples.
    nk : int
        Input delay, samples.
    form : str
        ``hysteretic``, ``increment`` or ``paper`` (`FORMS`).
    """

    na: int
    nb: int
    nk: int = 0
    form: str = "hysteretic"

    def __post_init__(self) -> None:
        if self.form not in FORMS:
            raise ConfigError(f"form must be one of {', '.join(FORMS)}, got {self.form!r}")
        if self.na < (0 if self.form == "paper" else 1) or self.nb < 0 or self.nk < 0:
            raise ConfigError(f"need na ≥ 1 (≥ 0 in the paper form), nb ≥ 0, nk ≥ 0; got "
                              f"na={self.na}, nb={self.nb}, nk={self.nk}")
        if max(self.na, self.nb, self.nk) > MAX_LAG:
            raise ConfigError(f"lags above {MAX_LAG} samples (na={self.na}, nb={self.nb}, "
                              f"nk={self.nk}) are not a NARMAX model; resample to a lower rate")
        if self.form != "paper" and self.nb < 1:
            raise ConfigError(f"the {self.form} form needs nb ≥ 1 (the input increment)")

    @property
    def span(self) -> int:
        """Samples of history a prediction needs (first predictable index)."""
        return max(self.na, self.nk + self.nb)

    @property
    def n_exogenous(self) -> int:
        """Regressor columns computed from the command alone."""
        return 1 + 2 * self.nb if self.form == "hysteretic" else self.nb + 1

    @property
    def incremental(self) -> bool:
        """Whether the coordinates are increments (every form but ``paper``)."""
        return self.form != "paper"

    @property
    def width(self) -> int:
        """The regressor's length d = na + `n_exogenous` (the MLP's input size)."""
        return self.na + self.n_exogenous

    def output_map(self, s: Scales) -> np.ndarray:
        """A (na, na): regressor output coordinates = A @ [y_n(k−1), …, y_n(k−na)]."""
        A = np.eye(self.na)
        if self.incremental:
            g = s.y_std / s.dy_std
            for i in range(1, self.na):
                A[i, i - 1], A[i, i] = g, -g
        return A

    def static_columns(self) -> np.ndarray:
        """Regressor columns kept when increments vanish (the rest evaluation)."""
        return np.array([0, self.na], dtype=np.int64) if self.form == "hysteretic" else \
            np.zeros(0, dtype=np.int64)

    def exogenous(self, u: np.ndarray, s: Scales) -> np.ndarray:
        """Shape: u (n,) [command unit] -> (n, n_exogenous); row k holds the columns for
        predicting y(k). Samples before the record repeat its first command (at rest)."""
        un = (u - s.u_mean) / s.u_std
        pad = self.nk + self.nb + 1
        padded = np.concatenate([np.full(pad, un[0]), un])

        def lag(j: int, x: np.ndarray) -> np.ndarray:
            return x[pad - j:pad - j + u.size]

        out = np.empty((self.n_exogenous, u.size))
        if self.form == "paper":
            for j in range(self.nb + 1):
                out[j] = lag(self.nk + j, padded)
        else:
            out[0] = lag(self.nk, padded)
            d = np.diff(padded, prepend=padded[0]) * (s.u_std / s.du_std)
            for j in range(self.nb):
                out[1 + j] = lag(self.nk + j, d)
                if self.form == "hysteretic":
                    out[1 + self.nb + j] = np.abs(out[1 + j])
        return np.ascontiguousarray(out.T)
