"""scikit-learn estimators (workbench.estimators): fit/predict/simulate/score on records,
clone, pickling, TimeSeriesSplit + GridSearchCV, and sklearn's own estimator checks where
they apply to a single-input dynamic model."""

import pickle
import warnings

import numpy as np
import pytest
from sklearn.base import clone
from sklearn.model_selection import GridSearchCV, TimeSeriesSplit

from workbench.errors import ConfigError
from workbench.estimators import (EXPECTED_FAILED_CHECKS, ArxRegressor, NarmaxRegressor,
                                  fit_percent)


def second_order(n=3000, seed=0, noise=0.0):
    """y(k) = 1.5 y(k−1) − 0.7 y(k−2) + 0.1 u(k) + 0.05 u(k−1): a lightly damped stage."""
    rng = np.random.default_rng(seed)
    u = np.repeat(rng.uniform(0, 10, n // 10 + 1), 10)[:n]  # held steps, as an APRBS
    y = np.zeros(n)
    for k in range(2, n):
        y[k] = 1.5 * y[k - 1] - 0.7 * y[k - 2] + 0.1 * u[k] + 0.05 * u[k - 1]
    return u.reshape(-1, 1), y + noise * rng.standard_normal(n)


def test_fit_percent_is_ljungs_fit():
    y = np.array([0.0, 1.0, 2.0, 3.0])
    assert fit_percent(y, y) == 100.0
    assert fit_percent(y, np.full(4, y.mean())) == pytest.approx(0.0)
    assert fit_percent(y, y + 10) < 0
    assert fit_percent(y, np.array([0, 1, np.nan, 3])) == -np.inf


def test_arx_identifies_a_linear_system_and_scores_its_free_run():
    u, y = second_order()
    est = ArxRegressor(na=2, nb=1).fit(u, y)
    np.testing.assert_allclose(est.model_.a, [1.5, -0.7], atol=1e-9)
    np.testing.assert_allclose(est.model_.b, [0.1, 0.05], atol=1e-9)
    assert est.score(u, y) > 99.99
    assert ArxRegressor(na=1, nb=0).fit(u, y).score(u, y) < 90  # too few lags: it shows
    shuffled = np.random.default_rng(1).permutation(y)
    assert ArxRegressor(na=2, nb=1).fit(u, shuffled).score(u, shuffled) < 20


def test_narmax_fits_the_check_scripts_system_with_the_trainers_model():
    rng = np.random.default_rng(0)
    u = rng.uniform(0, 100, 3000)
    y = np.convolve(u, [0.05, 0.03, 0.02], mode="full")[:3000] * 0.1
    est = NarmaxRegressor().fit(u.reshape(-1, 1), y)
    assert est.score(u.reshape(-1, 1), y) > 95  # free-run fit %
    assert [s["stage"] for s in est.report_["stages"]] == ["one-step", "simulation 100"]
    # the same trainer the CLI runs, on the same Records: the same parameters
    from workbench.estimators import _split
    from workbench.models.narmax import NarmaxConfig
    from workbench.training.narmax_fit import NarmaxFitConfig, fit_narmax

    train, val = _split(u, y, 0.15, 2, 1.0)
    model, _ = fit_narmax(NarmaxConfig(na=2, nb=2, hidden=5, form="paper", creep_taus_s=()),
                          NarmaxFitConfig(windows=(100,), max_iter=20, patience=10), train, val)
    np.testing.assert_array_equal(model.theta, est.model_.theta)


def test_predict_is_one_step_with_outputs_and_the_free_run_without():
    u, y = second_order(1000, noise=0.01)
    est = ArxRegressor(na=2, nb=1).fit(u, y)
    one = est.predict(u, y)
    np.testing.assert_array_equal(one, est.model_.predict(u[:, 0], y))
    free = est.predict(u)
    np.testing.assert_array_equal(free, est.simulate(u))
    m, v = est.model_, u[:, 0]
    by_hand = m.a[0] * y[1:-1] + m.a[1] * y[:-2] + m.b[0] * v[2:] + m.b[1] * v[1:-1] + m.c
    np.testing.assert_allclose(one[2:], by_hand, rtol=1e-12, atol=1e-12)  # from measured y
    assert not np.allclose(one, free)


def test_clone_params_pickle_and_an_idempotent_fit():
    u, y = second_order(800)
    est = NarmaxRegressor(hidden=3, max_iter=4, windows=(), seed=2)
    assert clone(est).get_params() == est.get_params()
    assert est.set_params(hidden=4).hidden == 4 and not hasattr(est, "model_")
    params = est.get_params()
    u_ro, y_ro = u.copy(), y.copy()
    u_ro.flags.writeable = y_ro.flags.writeable = False
    assert est.fit(u_ro, y_ro) is est and est.get_params() == params
    first = est.predict(u)
    np.testing.assert_array_equal(clone(est).fit(u, y).predict(u), first)  # same seed, same fit
    back = pickle.loads(pickle.dumps(est))
    np.testing.assert_array_equal(back.predict(u, y), est.predict(u, y))


def test_timeseriessplit_gridsearch_picks_the_system_order():
    u, y = second_order(2000, noise=0.002)
    grid = GridSearchCV(ArxRegressor(), {"na": [1, 2, 3], "nb": [0, 1]},
                        cv=TimeSeriesSplit(n_splits=3)).fit(u, y)
    assert grid.best_params_["na"] >= 2 and grid.best_params_["nb"] == 1
    assert grid.best_score_ > 99
    small = GridSearchCV(NarmaxRegressor(max_iter=3, windows=()), {"hidden": [2, 3]},
                         cv=TimeSeriesSplit(n_splits=2)).fit(u[:1200], y[:1200])
    assert np.isfinite(small.best_score_)


@pytest.mark.parametrize("bad, message", [
    (lambda u, y: (np.hstack([u, u]), y), r"u has shape \(500, 2\): give one column"),
    (lambda u, y: (u, y[:-1]), "y has 499 samples but u has 500"),
    (lambda u, y: (np.where(np.arange(500)[:, None] == 7, np.nan, u), y), "u: .*NaN"),
    (lambda u, y: (u[:2], y[:2]), "2 sample"),
])
def test_bad_records_are_refused_in_one_line(bad, message):
    u, y = second_order(500)
    for est in (ArxRegressor(na=2, nb=1), NarmaxRegressor(max_iter=1, windows=())):
        with pytest.raises(ConfigError, match=message) as info:
            est.fit(*bad(u, y))
        assert "\n" not in str(info.value)


@pytest.mark.parametrize("est", [ArxRegressor(), NarmaxRegressor(max_iter=2, windows=(),
                                                                 hidden=2)], ids=type)
def test_sklearns_estimator_checks_pass_where_they_apply(est):
    """Every check passes but the listed ones, which fail for the reasons listed — and each of
    those still fails (a check that starts passing must leave the list)."""
    from sklearn.utils.estimator_checks import check_estimator

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        results = check_estimator(est, on_fail=None)
    status: dict[str, set] = {}
    for r in results:
        status.setdefault(r["check_name"], set()).add(r["status"])
    failed = {name for name, s in status.items() if "failed" in s}
    expected = set(EXPECTED_FAILED_CHECKS)
    if isinstance(est, ArxRegressor):  # ARX has no max_iter, so no n_iter_ to expect, and
        expected.discard("check_non_transformer_estimators_n_iter")  # few parameters
        expected.discard("check_fit2d_1feature")
    assert failed == expected
    assert {"check_complex_data", "check_estimators_empty_data_messages",
            "check_estimator_sparse_array", "check_requires_y_none", "check_estimators_unfitted",
            "check_get_params_invariance", "check_estimator_cloneable"} <= \
        {name for name, s in status.items() if s == {"passed"}}


def test_a_record_shorter_than_the_networks_parameters_is_refused():
    u, y = second_order(20)
    with pytest.raises(ConfigError, match="18 training row.*cannot identify the 22 parameters"):
        NarmaxRegressor(hidden=3, validation_fraction=0).fit(u, y)
