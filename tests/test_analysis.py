"""The system-identification analysis (workbench.analysis): each figure on signals whose answer
is known, and `evaluate --analysis --figures` end to end on a tiny multisine acquisition."""

import json

import numpy as np
import pytest
import scipy.signal
from conftest import run_main as run_cli  # in this process: no command here needs its own

from workbench.analysis.bla import periods_of, robust_bla
from workbench.analysis.covariance import jacobian_covariance
from workbench.analysis.fit import fit_figures
from workbench.analysis.order import select_arx
from workbench.analysis.residuals import correlations

# a lightly damped discrete second-order filter (poles 0.95 e^{±0.2j})
B2, A2 = [0.02, 0.03], [1.0, -2 * 0.95 * np.cos(0.2), 0.95**2]


def test_fit_figures_on_known_signals():
    y = np.sin(np.linspace(0, 20, 2001))
    f = fit_figures(y + 0.1, y)
    assert f["rms"] == pytest.approx(0.1)
    assert f["nrms"] == pytest.approx(0.1 / np.std(y))
    assert f["nrmse_range"] == pytest.approx(0.1 / np.ptp(y))
    assert f["fit_percent"] == pytest.approx(100 * (1 - 0.1 / np.std(y)))
    mean = fit_figures(np.full_like(y, y.mean()), y)  # predicting the mean: NRMS 1, fit 0 %
    assert mean["nrms"] == pytest.approx(1.0) and mean["fit_percent"] == pytest.approx(0.0)


def test_white_residual_within_bounds_ar1_and_input_driven_outside():
    rng = np.random.default_rng(0)
    n = 5000
    u, w = rng.standard_normal(n), rng.standard_normal(n)
    white = correlations(w, u)
    assert white["white"] and white["independent"]
    assert white["bound"] == pytest.approx(1.96 / np.sqrt(n))
    assert white["acf"][0] == pytest.approx(1.0)
    ar1 = correlations(scipy.signal.lfilter([1.0], [1.0, -0.8], w), u)
    assert not ar1["white"] and ar1["acf"][1] == pytest.approx(0.8, abs=0.05)
    leak = correlations(w + 0.5 * np.roll(u, 3), u)  # the residual still holds u(k−3)
    assert not leak["independent"]
    assert leak["ccf"][list(leak["ccf_lags"]).index(3)] > 0.3


def _multisine_records(m, p, nonlinear, noise, n=1024, lines=np.arange(1, 201), seed=0):
    """M realisations × (1 transient + P) periods through the filter (then a cubic)."""
    rng = np.random.default_rng(seed)
    us, ys = [], []
    for _ in range(m):
        spec = np.zeros(n // 2 + 1, complex)
        spec[lines] = np.exp(1j * rng.uniform(0, 2 * np.pi, lines.size))
        x = np.fft.irfft(spec, n)
        x /= np.std(x)
        u = np.tile(x, p + 1)
        v = scipy.signal.lfilter(B2, A2, u)
        y = v + (0.3 * v**3 if nonlinear else 0) + noise * rng.standard_normal(u.size)
        us.append(periods_of(u, n, p + 1, drop=1))
        ys.append(periods_of(y, n, p + 1, drop=1))
    return np.stack(us), np.stack(ys), lines, n


def test_bla_of_a_linear_system_matches_its_frf_within_the_noise_level():
    u, y, lines, n = _multisine_records(1, 4, nonlinear=False, noise=0.05)
    b = robust_bla(u, y, lines)
    _, g0 = scipy.signal.freqz(B2, A2, worN=2 * np.pi * lines / n)
    z = np.abs(b["G"] - g0)**2 / b["var_noise"]  # each ≈ χ²₂/2: mean 1
    assert 0.6 < z.mean() < 1.5
    assert np.max(np.abs(b["G"] - g0) / np.sqrt(b["var_noise"])) < 5
    assert b["var_total"] is None  # one realisation: no total variance
    assert abs(b["out_of_band"]["ratio_db"]) < 3  # nothing but noise where nothing was excited


def test_a_static_nonlinearity_shows_distortion_above_noise():
    u, y, lines, _ = _multisine_records(4, 4, nonlinear=True, noise=0.01, seed=1)
    b = robust_bla(u, y, lines)
    assert np.median(b["var_distortion"] / b["var_noise"]) > 10  # M = 4 separates them
    assert b["out_of_band"]["ratio_db"] > 10  # and one record shows it off the excited lines
    u, y, lines, _ = _multisine_records(4, 4, nonlinear=False, noise=0.01, seed=1)
    lin = robust_bla(u, y, lines)
    assert np.median(lin["var_total"] / lin["var_noise"]) < 2  # linear: total ≈ noise


def test_aic_and_fpe_select_the_true_arx_order():
    rng = np.random.default_rng(3)
    n = 4000
    u = rng.standard_normal(n)
    e = 0.05 * rng.standard_normal(n)
    y = np.zeros(n)
    for k in range(2, n):  # ARX(2, 2): y(k) = 1.5y(k−1) − 0.7y(k−2) + b0 u(k) + b1 u(k−1) + b2 u(k−2)
        y[k] = 1.5 * y[k - 1] - 0.7 * y[k - 2] + 0.5 * u[k] + 0.3 * u[k - 1] + 0.2 * u[k - 2] + e[k]
    sel = select_arx([(u, y)], na_max=4, nb_max=4)
    assert sel["aic"] == {"na": 2, "nb": 2} and sel["fpe"] == {"na": 2, "nb": 2}
    assert len(sel["candidates"]) == 4 * 5


def test_standard_errors_shrink_as_one_over_root_n():
    rng = np.random.default_rng(4)
    theta = np.array([1.0, -2.0, 0.5])

    def se(n):
        X = rng.standard_normal((n, 3))
        e = X @ theta + 0.1 * rng.standard_normal(n)
        fit, *_ = np.linalg.lstsq(X, e, rcond=None)
        return np.array(jacobian_covariance(X, X @ fit - e)["std_errors"])

    ratio = se(400) / se(6400)  # 16× the data: ¼ the standard error
    assert np.all(np.abs(ratio - 4.0) < 0.6), ratio
    small = jacobian_covariance(np.eye(4, 3), np.zeros(4), frozen=np.array([0, 0, 1], bool))
    assert small["std_errors"][2] is None and small["fitted"] == 2


@pytest.fixture(scope="module")
def ws(tmp_path_factory):
    root = tmp_path_factory.mktemp("analysis")
    run_cli("acquire", "--plant", "p753", "--rate", "2000", "--excitation", "multisine",
            "--band", "1:100", "--periods", "4", "--duration", "2", "--seed", "1", "--out",
            "runs/ms.mcap", "--workspace", root)
    run_cli("datasets", "create", "ms", "--from", "runs/ms.mcap", "--workspace", root)
    run_cli("train", "narmax", "--dataset", "ms", "--out", "models/narmax", "--max-iter", "3",
            "--windows", "200", "--workspace", root, timeout=600)
    return root


def test_evaluate_analysis_figures_end_to_end(ws):
    out = run_cli("evaluate", "models/narmax", "--log", "runs/ms.mcap", "--analysis",
                  "--figures", "report", "--json", "--workspace", ws)
    result = json.loads(out.stdout)
    a = result["analysis"]
    assert set(a) == {"fit", "residuals", "bla", "bode", "arx_order", "covariance"}
    assert a["fit"]["all"]["free_run"]["nrms"] > 0
    assert a["bla"]["available"] and a["bla"]["periods"] == 3  # 4 periods, the first dropped
    assert a["bla"]["realisations"] == 1 and len(a["bla"]["f_hz"]) == 50  # 2…100 Hz by 2 Hz
    assert len(a["bode"]["model_linearised"]["magnitude_db"]) == 50
    assert a["covariance"]["parameters"] == len(a["covariance"]["std_errors"]) > 20
    assert "covariance" not in a["covariance"]  # ~100 parameters: no matrix in the JSON
    folder = ws / "report"
    md = (folder / "report.md").read_text()
    for section in ("## Fit", "## Residual correlation", "## Best linear approximation",
                    "## Bode", "## ARX order selection", "## Parameter covariance",
                    "![bode.png](bode.png)"):
        assert section in md
    for name in ("free_run", "error", "hysteresis", "bode"):
        for ext in ("png", "svg"):
            assert (folder / f"{name}.{ext}").stat().st_size > 10_000, f"{name}.{ext}"
    assert (folder / "free_run.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert json.loads((folder / "evaluation.json").read_text())["analysis"]["bla"]["lines"] == 50
    again = run_cli("evaluate", "models/narmax", "--log", "runs/ms.mcap", "--analysis",
                    "--figures", "report", "--workspace", ws, check=False)
    assert again.returncode == 2 and "report.md exists" in again.stderr
    assert len(again.stderr.strip().splitlines()) == 1
    bare = run_cli("evaluate", "models/narmax", "--log", "runs/ms.mcap", "--figures", "x",
                   "--workspace", ws, check=False)
    assert bare.returncode == 2 and "--analysis" in bare.stderr


def test_simulated_linearisation_of_a_linear_model_is_its_transfer_function():
    from workbench.analysis.bode import arx_response, simulated_response
    from workbench.models.arx import ArxConfig, ArxModel

    model = ArxModel(ArxConfig(na=2, nb=1), np.array([1.5, -0.7]), np.array([0.5, 0.3]), 0.2,
                     1000.0)
    lines = np.arange(1, 120)
    exact = arx_response(model, lines, 512)
    _, g0 = scipy.signal.freqz([0.5, 0.3], [1.0, -1.5, 0.7], worN=2 * np.pi * lines / 512)
    np.testing.assert_allclose(exact, g0, rtol=1e-12)
    sim = simulated_response(model, lines, 512, u0=1.0, y0=6.0, amplitude=0.01)
    np.testing.assert_allclose(sim, exact, rtol=1e-3)


def test_the_rerun_model_view_carries_the_analysis(ws):
    import rerun.chunk as rc

    run_cli("view", "models/narmax", "--log", "runs/ms.mcap", "--save", "runs/model.rrd",
            "--workspace", ws)
    store = rc.RrdReader(str(ws / "runs" / "model.rrd")).store().stream().collect()
    text = store.reader(index="time", contents="/model/metadata").to_pandas()
    doc = text["/model/metadata:TextDocument:text"].dropna().iloc[0][0]
    for section in ("NRMS (RMS/σ)", "## Residual correlation", "## Best linear approximation",
                    "## ARX order selection", "## Parameter covariance"):
        assert section in doc
