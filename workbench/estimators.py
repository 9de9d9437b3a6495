"""scikit-learn estimators for the model families: fit dynamic models on plain arrays.

`NarmaxRegressor` trains the NARMAX MLP of `001_…` eq. 3–6 with the trainer the ``workbench
train narmax`` verb runs (`workbench.training.narmax_fit.fit_narmax`: Levenberg–Marquardt on
the one-step error, then on the simulation error); `ArxRegressor` the ARX baseline
(`workbench.models.arx.ArxModel.fit`). Both are ``BaseEstimator`` + ``RegressorMixin``, so
``clone``, ``get_params``/``set_params``, ``TimeSeriesSplit`` and ``GridSearchCV`` work.

A dynamic model maps an input *sequence* to an output *sequence*: rows are consecutive
samples of one record, never shuffled, and the model needs ``span`` samples of history
before its first prediction. Hence:

- ``fit(u, y)``: u (n, 1) or (n,) [input unit], y (n,) [output unit], one contiguous record.
- ``predict(u, y)``: one step ahead from the measured outputs y; ``predict(u)`` without y
  is the free run (there is nothing measured to predict from), so sklearn's ``predict(X)``
  still means "the model's output for this input".
- ``simulate(u, y_init=…)``: the free run, the first ``span`` outputs taken from y_init.
- ``score(u, y)``: the free-run **fit** in percent, ``100 (1 − ‖y − ŷ‖ / ‖y − ȳ‖)`` over the
  samples after the first ``span`` (Ljung's fit, System Identification Toolbox ``compare``).
  Not the one-step R² of ``RegressorMixin``: at a 10 kHz control rate consecutive samples are
  nearly equal, so any model's one-step R² is ≈ 1 and cannot rank models, whereas the free
  run is what a controller relies on (every table of the workbench judges models by it).
  ``GridSearchCV`` maximises it; 100 is a perfect free run, 0 the mean, negative worse.

sklearn's generic ``check_estimator`` assumes i.i.d. rows of any number of features; the
checks that cannot hold for a single-input dynamic model are listed in `EXPECTED_FAILED_CHECKS`
with the reason (tests/test_estimators.py runs the rest).
"""

from __future__ import annotations

import numpy as np
from sklearn.base import BaseEstimator, RegressorMixin
from sklearn.utils.validation import check_is_fitted

from workbench.errors import ConfigError

__all__ = ["NarmaxRegressor", "ArxRegressor", "fit_percent", "EXPECTED_FAILED_CHECKS"]

_SISO = ("the check fits on several input columns; a single-input model takes one (this "
         "behaviour is tested on one column in tests/test_estimators.py)")
_ORDER = "rows are consecutive samples of one record: a dynamic model's output depends on order"
# sklearn's generic checks that cannot hold for a single-input dynamic model, and why; tests/
# test_estimators.py runs check_estimator with them expected to fail and every other passing
EXPECTED_FAILED_CHECKS = {name: _SISO for name in (
    "check_fit_score_takes_y", "check_estimators_overwrite_params",
    "check_dont_overwrite_parameters", "check_estimators_fit_returns_self",
    "check_readonly_memmap_input", "check_n_features_in_after_fitting",
    "check_positive_only_tag_during_fit", "check_estimators_dtypes", "check_dtype_object",
    "check_pipeline_consistency", "check_estimators_nan_inf", "check_estimators_pickle",
    "check_f_contiguous_array_estimator", "check_regressors_train",
    "check_regressor_data_not_an_array", "check_regressors_no_decision_function",
    "check_supervised_y_2d", "check_regressors_int", "check_dict_unchanged",
    "check_fit_idempotent", "check_fit_check_is_fitted", "check_n_features_in",
    "check_fit2d_predict1d", "check_fit2d_1sample", "check_non_transformer_estimators_n_iter")}
EXPECTED_FAILED_CHECKS |= {
    "check_methods_sample_order_invariance": _ORDER,
    "check_methods_subset_invariance": _ORDER + "; predicting a subset is another record",
    "check_fit2d_1feature": "NarmaxRegressor: the check's 10 samples are fewer than the "
                            "network's parameters, refused with a ConfigError saying so (the "
                            "ARX has few enough parameters and passes)",
    "check_fit1d": "a record of one input is naturally 1-D: u of shape (n,) is accepted on "
                   "purpose, as (n, 1)",
}


def fit_percent(y: np.ndarray, y_hat: np.ndarray) -> float:
    """Ljung's fit [%]: ``100 (1 − ‖y − ŷ‖ / ‖y − ȳ‖)``; −inf for a non-finite prediction.

    Parameters
    ----------
    y, y_hat : (n,) arrays
        Measured and predicted outputs [output unit].
    """
    y, y_hat = np.asarray(y, dtype=np.float64), np.asarray(y_hat, dtype=np.float64)
    if not np.all(np.isfinite(y_hat)):
        return -np.inf
    spread = np.linalg.norm(y - y.mean())
    if spread == 0:
        raise ConfigError("the measured output does not vary; a fit % is undefined")
    return float(100.0 * (1.0 - np.linalg.norm(y - y_hat) / spread))


def _column(x, name: str) -> np.ndarray:
    """``x`` as a finite float64 (n,) column: sklearn's own checks (complex, sparse, empty,
    NaN), then one column. Refused in one line, as a `ConfigError` (a ValueError)."""
    from sklearn.utils.validation import check_array

    try:
        x = check_array(x, ensure_2d=False, dtype=np.float64, input_name=name)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{name}: {str(exc).splitlines()[0]}") from None
    if x.ndim == 2 and x.shape[1] == 1:
        x = x[:, 0]
    if x.ndim != 1:
        raise ConfigError(f"{name} has shape {x.shape}: give one column, (n,) or (n, 1); "
                          f"{_SISO}")
    return np.ascontiguousarray(x)


def _record(u, y=None) -> tuple[np.ndarray, np.ndarray | None]:
    """u as (n,) float64 from (n,) or (n, 1); y as (n,). Refused in one line otherwise."""
    u = _column(u, "u")
    if y is None:
        return u, None
    y = _column(y, "y")
    if y.shape != u.shape:
        raise ConfigError(f"y has {y.size} samples but u has {u.size}; give one output per "
                          "input sample")
    return u, y


def _fit_record(u, y, name: str):
    """The record ``fit`` takes; y is required (sklearn's wording, so its checks know it)."""
    if y is None:
        raise ConfigError(f"{name} requires y to be passed, but the target y is None: a "
                          "dynamic model is fitted on a record of inputs and outputs")
    return _record(u, y)


class _Dynamic(RegressorMixin, BaseEstimator):
    """What both families share: the record checks, predict, simulate and the fit % score."""

    def _fitted(self):
        check_is_fitted(self, "model_")
        return self.model_

    def _need(self, n: int, span: int, what: str) -> None:
        if n <= span:
            raise ConfigError(f"{what}: {n} sample(s), but the lags need more than {span} "
                              "samples of history; give a longer record or shorter lags")

    def predict(self, u, y=None):
        """One step ahead from measured outputs ``y``; the free run when ``y`` is omitted.

        Parameters
        ----------
        u : (n, 1) or (n,) array
            Inputs [input unit].
        y : (n,) array, optional
            Measured outputs [output unit]; the first ``span_`` are copied.

        Returns
        -------
        (n,) array
            Predicted outputs [output unit].
        """
        model = self._fitted()
        u, y = _record(u, y)
        if y is None:
            return self.simulate(u)
        self._need(u.size, self.span_, "predict")
        return model.predict(u, y)

    def simulate(self, u, y_init=None):
        """Free run: the model's own past outputs fed back, from ``y_init``.

        Parameters
        ----------
        u : (n, 1) or (n,) array
            Inputs [input unit].
        y_init : array of at least ``span_`` values, optional
            The first outputs [output unit]; default the training output's mean.

        Returns
        -------
        (n,) array
            Simulated outputs [output unit]; the first ``span_`` are ``y_init``'s.
        """
        model = self._fitted()
        u, _ = _record(u)
        self._need(u.size, self.span_, "simulate")
        y0 = np.full(self.span_ + 1, self.y_mean_) if y_init is None else \
            np.asarray(y_init, dtype=np.float64).reshape(-1)
        if y0.size < self.span_:
            raise ConfigError(f"y_init has {y0.size} value(s); the free run needs the first "
                              f"{self.span_}")
        return model.simulate(u, y_init=y0)

    def score(self, u, y, sample_weight=None):
        """Free-run fit [%] from the first ``span_`` measured outputs (see the module notes).

        Parameters
        ----------
        u : (n, 1) or (n,) array
            Inputs [input unit].
        y : (n,) array
            Measured outputs [output unit].
        sample_weight : None
            Not supported: a record has no sample weights.
        """
        if sample_weight is not None:
            raise ConfigError("score: sample weights do not apply to a free run of a record")
        u, y = _record(u, y)
        y_hat = self.simulate(u, y_init=y)
        return fit_percent(y[self.span_:], y_hat[self.span_:])

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.input_tags.allow_nan = False
        tags.target_tags.required = True
        tags.non_deterministic = False
        return tags


class NarmaxRegressor(_Dynamic):
    """NARMAX MLP (`001_…` eq. 3–6) as a scikit-learn regressor.

    Defaults are a small generic NARX that fits a few thousand samples in seconds; the
    ``workbench train narmax`` model of a piezo stage is
    ``NarmaxRegressor(na=3, nb=2, hidden=10, form="hysteretic", creep_taus_s=(0.1, 1, 10),
    windows=(200, 2000, 20000), max_iter=100, rate_hz=10000)``.

    Parameters
    ----------
    na, nb, nk : int
        Output lags, input lags (nb + 1 input terms) and input delay [samples].
    hidden : int
        tanh hidden neurons.
    form : str
        Regressor form: ``paper`` (eq. 3–6 as printed), ``increment`` or ``hysteretic``
        (`workbench.models.features`).
    creep_taus_s : tuple of float
        Output creep bank time constants [s]; ``()`` for none.
    windows : tuple of int
        Simulation-error training windows after the one-step stage [samples]; ``()`` trains
        on the one-step error only.
    max_iter, patience : int
        Levenberg–Marquardt iterations per stage, and without a better validation score.
    validation_fraction : float
        The last fraction of the record, held out for early stopping on its free run (0: the
        training error decides).
    rate_hz : float
        The record's sample rate [Hz] (the creep bank's time constants use it).
    seed : int
        Initial weights' seed.

    Attributes
    ----------
    model_ : workbench.models.narmax.NarmaxModel
        The fitted model (the same object a ``models/NAME`` artifact loads).
    report_ : dict
        The trainer's report: stages, iterations, errors.
    span_ : int
        Samples of history before the first prediction.
    """

    def __init__(self, na=2, nb=2, nk=0, hidden=5, form="paper", creep_taus_s=(),
                 windows=(100,), max_iter=20, patience=10, validation_fraction=0.15,
                 rate_hz=1.0, seed=0):
        self.na, self.nb, self.nk, self.hidden, self.form = na, nb, nk, hidden, form
        self.creep_taus_s, self.windows = creep_taus_s, windows
        self.max_iter, self.patience = max_iter, patience
        self.validation_fraction, self.rate_hz, self.seed = validation_fraction, rate_hz, seed

    def fit(self, u, y=None):
        """Train on one contiguous record.

        Parameters
        ----------
        u : (n, 1) or (n,) array
            Inputs [input unit].
        y : (n,) array
            Outputs [output unit].

        Returns
        -------
        self
        """
        from workbench.models.narmax import NarmaxConfig, n_params
        from workbench.training.narmax_fit import NarmaxFitConfig, fit_narmax

        u, y = _fit_record(u, y, type(self).__name__)
        config = NarmaxConfig(na=self.na, nb=self.nb, nk=self.nk, hidden=self.hidden,
                              form=self.form, creep_taus_s=tuple(self.creep_taus_s))
        span = config.lags().span
        train, val = _split(u, y, self.validation_fraction, span, self.rate_hz)
        self._need(train.inputs[0].size, span + 1, "fit")
        rows, params = train.inputs[0].size - span, n_params(config)
        if rows <= params:  # the trainer's parameter covariance needs more residuals
            raise ConfigError(f"fit: {rows} training row(s) cannot identify the {params} "
                              "parameters of this network; give a longer record, or fewer "
                              "hidden neurons or lags")
        fit = NarmaxFitConfig(windows=tuple(int(w) for w in self.windows),
                              max_iter=int(self.max_iter), patience=int(self.patience),
                              seed=int(self.seed))
        self.model_, self.report_ = fit_narmax(config, fit, train, val)
        self.span_, self.y_mean_, self.n_features_in_ = span, float(y.mean()), 1
        return self


class ArxRegressor(_Dynamic):
    """Linear ARX baseline ``y(k) = Σ a_i y(k−i) + Σ b_j u(k−nk−j) + c`` (least squares).

    Parameters
    ----------
    na, nb, nk : int
        Output lags, input lags (nb + 1 input terms) and input delay [samples].
    rate_hz : float
        The record's sample rate [Hz] (recorded with the model).

    Attributes
    ----------
    model_ : workbench.models.arx.ArxModel
    span_ : int
    """

    def __init__(self, na=3, nb=2, nk=0, rate_hz=1.0):
        self.na, self.nb, self.nk, self.rate_hz = na, nb, nk, rate_hz

    def fit(self, u, y=None):
        """Least squares on one contiguous record (u (n, 1) or (n,), y (n,)); returns self."""
        from workbench.models.arx import ArxConfig, ArxModel

        u, y = _fit_record(u, y, type(self).__name__)
        config = ArxConfig(na=int(self.na), nb=int(self.nb), nk=int(self.nk))
        self._need(u.size, config.span + 1, "fit")
        self.model_ = ArxModel.fit(config=config, segments=[(u, y)], rate_hz=float(self.rate_hz))
        self.span_, self.y_mean_, self.n_features_in_ = config.span, float(y.mean()), 1
        return self


def _split(u, y, fraction: float, span: int, rate_hz: float):
    """Training and validation `Records` of one record: the last ``fraction`` validates."""
    from workbench.training.records import Records

    if not 0 <= fraction < 1:
        raise ConfigError(f"validation_fraction must be in [0, 1), got {fraction}")
    n_val = int(round(u.size * fraction))
    if n_val <= span + 1:  # too short to free-run: the training error decides
        n_val = 0
    cut = u.size - n_val
    train = Records([u[:cut]], [y[:cut]], float(rate_hz), [True])
    val = Records([u[cut:]], [y[cut:]], float(rate_hz), [False]) if n_val else \
        Records([], [], float(rate_hz), [])
    return train, val
