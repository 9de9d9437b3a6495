"""Training views: regressors and windows, checked against per-sample loops."""

import numpy as np
import pytest
from test_datasets import build, make_log, ws  # noqa: F401  (fixture)

from workbench.datasets import DatasetVersion, Split, lagged, multistep, narx, narx_terms, windows


class FakeSplit(Split):
    def __init__(self, segments):
        super().__init__("train", [], sum(s["command"].size for s in segments))
        self._segs = segments

    def segments(self, columns=None):
        yield from self._segs


def _segment(n, seed):
    rng = np.random.default_rng(seed)
    return {"command": rng.normal(size=n), "displacement": rng.normal(size=n)}


def test_narx_rows_follow_the_papers_equation():
    seg = _segment(50, 0)
    X, y = narx(FakeSplit([seg]), na=3, nb=2, nk=1)
    u, yy = seg["command"], seg["displacement"]
    rows = [[yy[k - 1], yy[k - 2], yy[k - 3], u[k - 1], u[k - 2], u[k - 3]] for k in range(3, 50)]
    assert np.array_equal(X, np.array(rows))
    assert np.array_equal(y, yy[3:])


def test_multistep_targets_and_presumed_future_commands():
    seg = _segment(40, 1)
    X, Y = multistep(FakeSplit([seg]), na=2, nb=2, horizon=3, nk=1)
    u, y = seg["command"], seg["displacement"]
    k = 2  # the first row: the oldest term is u(k + 1 - nk - nb) = u(k - 2)
    assert np.array_equal(Y[0], [y[k + 1], y[k + 2], y[k + 3]])
    assert np.array_equal(X[0], [y[k], y[k - 1], u[k + 2], u[k + 1], u[k], u[k - 1], u[k - 2]])
    assert X.shape == (40 - 2 - 3, 2 + 3 + 2)


def test_rows_and_windows_never_cross_segments():
    a, b = _segment(30, 2), _segment(30, 3)
    a["command"][:] = 1.0
    b["command"][:] = -1.0
    X, _ = narx(FakeSplit([a, b]), na=2, nb=3)
    assert len(X) == 2 * (30 - 3)
    assert all(np.all(r[2:] == r[2]) for r in X)  # never a mix of the two segments' commands
    U, Y = windows(FakeSplit([a, b]), inputs=["command"], outputs=["displacement"], length=10,
                   burn_in=2, stride=5)
    assert U.shape == (2 * 4, 12, 1)
    assert all(np.all(w == w[0]) for w in U)


def test_lagged_with_leads_matches_a_loop():
    seg = _segment(100, 4)
    terms = [("displacement", -2), ("command", 0), ("command", 3)]
    rows = lagged(seg, terms)
    loop = [[seg["displacement"][k + 2], seg["command"][k], seg["command"][k - 3]]
            for k in range(3, 98)]
    assert np.array_equal(rows, np.array(loop))
    assert narx_terms(output="y", inputs=["u"], na=1, nb=1, nk=1) == [("y", 1), ("u", 1), ("u", 2)]


def test_views_on_a_real_version(ws):  # noqa: F811
    make_log(ws.runs / "a.mcap", n=3000)
    build(ws, "runs/a.mcap", segments=((0, 1.0), (1.5, None)))
    ds = DatasetVersion.open("d@v1", ws)
    train = ds.split("train")
    assert train.rows == 700 + 1050 and len(train.files) == 2
    X, y = narx(train, output="command", inputs=["displacement"], na=2, nb=1)  # inverse roles
    assert X.shape == (700 - 2 + 1050 - 2, 4)
    assert train.frame().collect().height == 1750
    with pytest.raises(Exception, match="no segment of 5000"):
        windows(train, inputs=["command"], outputs=["displacement"], length=5000)
