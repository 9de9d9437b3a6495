"""Two-network models: the cascade of `001_…` §II and the inverse-motion pair of `004_…`.

Cascade (eq. 2): u → hysteresis submodel → f → dynamic submodel → y. The hysteresis
submodel is identified on a fixed-frequency record, where the dynamics are a unit map and f
is replaced by the measured y; the dynamic submodel on varied-frequency records, fed by the
trained hysteresis submodel. The dynamic submodel uses the ``increment`` form: its equilibrium
must be y = G(1)·f, which the hysteretic form (every constant point an equilibrium) forbids.

Inverse motion (eq. 9–13): F, the end-effector motion estimator
y_ef(k) = F(y_ef(k−1…k−na), y(k…k−nb)) — the increment form fits it, since an end-effector
resting on a still stack stays wherever it is — and F⁻¹,
ŷ(k) = F⁻¹(r_ef(k), y_ef(k−1…k−na), y(k−1…k−nb)), the stack position that brings the
end-effector to r_ef(k), trained by back-propagating (F(…, ŷ(k), …) − r_ef(k))² through the
frozen F.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from workbench.models.narmax import NarmaxModel


@dataclass
class CascadeModel:
    """The cascade of `001_…` eq. 2: the ``hysteresis`` submodel's free-run output f feeds
    the ``dynamic`` submodel; commands u (n,) in V, outputs y (n,) in µm."""

    hysteresis: NarmaxModel
    dynamic: NarmaxModel
    family: str = "cascade"

    @property
    def config(self):
        """The hysteresis submodel's config (its roles and lags name the model's)."""
        return self.hysteresis.config

    @property
    def rate_hz(self) -> float:
        """The sample rate, Hz."""
        return self.hysteresis.rate_hz

    def force(self, u: np.ndarray, *, y_init: np.ndarray) -> np.ndarray:
        """The hysteresis submodel's output f for the commands u (free run)."""
        return self.hysteresis.simulate(u, y_init=y_init)

    def simulate(self, u: np.ndarray, *, y_init: np.ndarray) -> np.ndarray:
        """Free run of the cascade (`NarmaxModel.simulate` of each submodel in turn).

        Parameters
        ----------
        u : ndarray, shape (n,)
            Commands, V.
        y_init : ndarray, shape (≥ na,)
            Measured displacements, µm, that start both free runs.

        Returns
        -------
        ndarray, shape (n,)
            Displacement, µm.
        """
        return self.dynamic.simulate(self.force(u, y_init=y_init), y_init=y_init)

    def predict(self, u: np.ndarray, y: np.ndarray, *, steps_ahead: int = 1) -> np.ndarray:
        """The dynamic submodel's k-step predictions, fed by the hysteresis submodel's free
        run on the commands.

        Parameters
        ----------
        u : ndarray, shape (n,)
            Commands, V.
        y : ndarray, shape (n,)
            Measured displacements, µm.
        steps_ahead : int
            k ≥ 1 (`NarmaxModel.predict`).

        Returns
        -------
        ndarray, shape (n,)
            Predicted displacement, µm.
        """
        return self.dynamic.predict(self.force(u, y_init=y), y, steps_ahead=steps_ahead)

    def describe(self) -> dict:
        """JSON-ready summary of both submodels."""
        return {"family": self.family, "hysteresis": self.hysteresis.describe(),
                "dynamic": self.dynamic.describe(), "rate_hz": self.rate_hz}


@dataclass
class InverseMotionModel:
    """F (a NARMAX from stack to end-effector) and F⁻¹ (an MLP) of `004_…`.

    Attributes
    ----------
    estimator : NarmaxModel
        F: stack displacement [µm] in, end-effector position [µm] out.
    W1, b1 : ndarray, shapes (hidden, n_terms), (hidden,)
        F⁻¹'s hidden layer, on normalised `inverse_terms` rows.
    W2, b2 : ndarray, shape (hidden,); float
        Its output layer, normalised by the estimator's input scales.
    x_mean, x_std : ndarray, shape (n_terms,)
        The regressors' normalisation, µm.
    """

    estimator: NarmaxModel
    W1: np.ndarray = field(repr=False)
    b1: np.ndarray = field(repr=False)
    W2: np.ndarray = field(repr=False)
    b2: float = 0.0
    x_mean: np.ndarray = field(default=None, repr=False)
    x_std: np.ndarray = field(default=None, repr=False)
    family: str = "inverse"

    @property
    def config(self):
        """F's config."""
        return self.estimator.config

    @property
    def rate_hz(self) -> float:
        """The sample rate, Hz."""
        return self.estimator.rate_hz

    def inverse_terms(self) -> list[tuple[str, int]]:
        """Regressors of F⁻¹ (eq. 11): r_ef(k) as end_effector lag 0, then the lags."""
        c = self.estimator.config
        return ([("end_effector", 0)] + [("end_effector", i) for i in range(1, c.na + 1)]
                + [("displacement", j) for j in range(1, c.nb + 1)])

    def stack_target(self, rows: np.ndarray) -> np.ndarray:
        """F⁻¹ on raw regressor rows (inverse_terms order) -> stack positions [um]."""
        x = (rows - self.x_mean) / self.x_std
        s = self.estimator.scales
        return (np.tanh(x @ self.W1.T + self.b1) @ self.W2 + self.b2) * s.u_std + s.u_mean

    def simulate(self, u: np.ndarray, *, y_init: np.ndarray) -> np.ndarray:
        """F's free run: end-effector position from the stack's (u is the stack here).

        Parameters
        ----------
        u : ndarray, shape (n,)
            Stack displacement, µm.
        y_init : ndarray, shape (≥ na,)
            Measured end-effector positions, µm, that start the run.

        Returns
        -------
        ndarray, shape (n,)
            End-effector position, µm.
        """
        return self.estimator.simulate(u, y_init=y_init)

    def predict(self, u: np.ndarray, y: np.ndarray, *, steps_ahead: int = 1) -> np.ndarray:
        """F's k-step predictions (`NarmaxModel.predict`).

        Parameters
        ----------
        u : ndarray, shape (n,)
            Stack displacement, µm.
        y : ndarray, shape (n,)
            Measured end-effector position, µm.
        steps_ahead : int
            k ≥ 1.

        Returns
        -------
        ndarray, shape (n,)
            Predicted end-effector position, µm.
        """
        return self.estimator.predict(u, y, steps_ahead=steps_ahead)

    def describe(self) -> dict:
        """JSON-ready summary: F, F⁻¹'s regressors and normalisation."""
        return {"family": self.family, "estimator": self.estimator.describe(),
                "inverse_terms": [list(t) for t in self.inverse_terms()],
                "x_mean": self.x_mean.tolist(), "x_std": self.x_std.tolist(),
                "rate_hz": self.rate_hz}
