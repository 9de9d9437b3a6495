"""The state-space family (subspace encoder): the torch-free runtime equals its torch twin, a
short fit identifies a nonlinear system far better than its linear start, bad input is refused
with what to change, and the family trains, saves, loads and evaluates from the command line."""

import json
import subprocess
import sys

import numpy as np
import pytest
import torch
from conftest import ROOT
from conftest import run_main as run_cli  # in this process: no command here needs its own

from workbench.errors import ConfigError
from workbench.models import artifacts
from workbench.models.ss import SsConfig, SsModel, SsScales
from workbench.training.records import Records
from workbench.training.ss_fit import SsFitConfig, TorchSs, fit_ss, linear_start, validation_rmse

SMALL = SsConfig(nx=2, na=4, nb=4, hidden=8, encoder_hidden=8, output_hidden=4)


def _system(n, seed):
    """A Duffing-like second-order system with a saturating spring, sampled: its free run
    needs the nonlinearity (a linear model leaves a clear error)."""
    rng = np.random.default_rng(seed)
    u = np.convolve(rng.standard_normal(n + 50), np.ones(6) / 6, mode="same")[:n] * 2.0
    y, v, out = 0.0, 0.0, np.empty(n)
    for k in range(n):
        out[k] = y
        a = u[k] - 0.3 * v - np.tanh(2.0 * y) * 1.5
        v, y = v + 0.1 * a, y + 0.1 * v
    return u, out + 1e-3 * rng.standard_normal(n)


def _model(seed=0, config=SMALL):
    torch.manual_seed(seed)
    net = TorchSs(config).double()
    return net, SsModel(config, SsScales(0.1, 2.0, -0.3, 0.5), 100.0, net.weights())


LINEAR_H = SsConfig(nx=2, na=4, nb=4, hidden=8, encoder_hidden=8, output_hidden=0)


@pytest.mark.parametrize("config", [SMALL, LINEAR_H], ids=["tanh-h", "linear-h"])
@pytest.mark.filterwarnings("ignore:Initializing zero-element tensors")  # h's empty layer
def test_runtime_reproduces_the_torch_twin(config):
    net, model = _model(config=config)
    with torch.no_grad():  # pre-activations well beyond ±3, so tanh's saturation is exercised
        for mlp in (net.enc, net.f, net.h):
            mlp.inner.weight.mul_(8.0)
    model = SsModel(config, model.scales, model.rate_hz, net.weights())
    u, y = _system(300, 1)  # 296 steps: the output map's blocks of 128 and a partial one
    free = model.simulate(u, y_init=y)
    n = config.span
    un, yn = (u - 0.1) / 2.0, (y + 0.3) / 0.5
    past = torch.as_tensor(np.concatenate([un[:n][-config.nb:], yn[:n][-config.na:]]))[None]
    with torch.no_grad():
        ref = net(past, torch.as_tensor(un[n:])[None])[0].numpy() * 0.5 - 0.3
    np.testing.assert_allclose(free[n:], ref, rtol=1e-9, atol=1e-9)
    np.testing.assert_array_equal(free[:n], y[:n])  # the encoder's window, as measured
    one = model.predict(u, y)
    with torch.no_grad():
        k = np.arange(n, u.size)
        X = np.concatenate([un[k[:, None] - np.arange(config.nb, 0, -1)],
                            yn[k[:, None] - np.arange(config.na, 0, -1)]], axis=1)
        ref1 = net.h(net.enc(torch.as_tensor(X)))[:, 0].numpy() * 0.5 - 0.3
    np.testing.assert_allclose(one[n:], ref1, rtol=1e-9, atol=1e-9)


def test_linear_start_is_the_least_squares_arx_model():
    """Before any step, the network's free run is the ARX(nx, nx) model's simulation."""
    u, y = _system(2000, 2)
    config = SsConfig(nx=2, na=4, nb=4, hidden=8, encoder_hidden=8, output_hidden=4)
    net = TorchSs(config).double()
    un, yn = torch.as_tensor(u), torch.as_tensor(y)
    info = linear_start(net, un, yn, torch.arange(4, 2000))
    assert info["used"]
    with torch.no_grad():
        for m in (net.enc, net.f, net.h):
            m.outer.weight.zero_()
    model = SsModel(config, SsScales(0.0, 1.0, 0.0, 1.0), 10.0, net.weights())
    X = np.stack([y[1:-1], y[:-2], u[1:-1], u[:-2]], axis=1)
    theta = np.linalg.lstsq(X, y[2:], rcond=None)[0]
    arx = list(y[:4])
    for k in range(4, 2000):
        arx.append(theta @ [arx[k - 1], arx[k - 2], u[k - 1], u[k - 2]])
    # the encoder starts the state from measured lags, the ARX recursion from its own
    np.testing.assert_allclose(model.simulate(u, y_init=y)[50:], np.array(arx)[50:], atol=2e-3)


def test_short_fit_identifies_a_nonlinear_system():
    u, y = _system(3000, 3)
    uv, yv = _system(1000, 4)
    train, val = Records([u], [y], 10.0, [True]), Records([uv], [yv], 10.0, [True])
    # bounded by evaluations, not wall time, so the result does not depend on the machine's load
    fit = SsFitConfig(sections=30, stride=30, eval_every=10, max_iter=250, time_budget_s=600)
    model, report = fit_ss(SMALL, fit, train, val)
    first = report["curve"][0]["val"]
    assert report["linear_start"]["used"]
    assert report["best_val"] < 0.2 * first, report["curve"]  # measured 0.072 vs 1.12
    assert report["best_val"] == pytest.approx(validation_rmse(model, val))
    assert report["best_val"] < 0.1 * yv.std()


def _scripted_fit(monkeypatch, scores, **fit):
    """Train briefly with the validation free run replaced by ``scores``, one per check."""
    from workbench.training import ss_fit

    it = iter(scores)
    monkeypatch.setattr(ss_fit, "validation_rmse", lambda model, records: next(it))
    u, y = _system(400, 6)
    records = Records([u], [y], 10.0, [True])
    config = SsFitConfig(sections=10, stride=10, eval_every=1, time_budget_s=600, **fit)
    return fit_ss(SMALL, config, records, records)[1]


def test_plateau_is_judged_on_the_gain_over_the_patience_window(monkeypatch):
    # a steady 0.2 % a check is 1.2 % over 6 checks: still learning (a per-check 0.5 % rule
    # stopped here after 6 checks); it runs on to max_iter
    falling = [10.0 * 0.998 ** k for k in range(200)]
    report = _scripted_fit(monkeypatch, falling, patience=6, max_iter=40)
    assert report["reason"].startswith("max_iter"), report["reason"]
    assert report["best_val"] == pytest.approx(falling[len(report["curve"]) - 1])
    # 0.05 % a check is 0.3 % over 6: a plateau, found 6 checks after the first one
    slow = [10.0 * 0.9995 ** k for k in range(200)]
    report = _scripted_fit(monkeypatch, slow, patience=6, max_iter=1000)
    assert report["reason"].startswith("validation plateau") and len(report["curve"]) == 7
    # a worse check does not count as progress, and the best model seen is the one kept
    bumpy = [10.0, 9.0, 9.5, 9.2, 9.1, 9.3, 9.05, 9.2, 9.2]
    report = _scripted_fit(monkeypatch, bumpy, patience=3, max_iter=1000)
    assert len(report["curve"]) == 5 and report["best_val"] == 9.0


def test_bad_input_is_refused_with_what_to_change():
    _, model = _model()
    u, y = _system(50, 5)
    with pytest.raises(ConfigError, match="encoder needs the first 4 measured samples"):
        model.simulate(u[:4], y_init=y[:4])
    u[20] = np.nan
    with pytest.raises(ConfigError, match="sample 20 .*not finite"):
        model.simulate(u, y_init=y)
    short = Records([u[:20]], [y[:20]], 10.0, [True])
    with pytest.raises(ConfigError, match="--na/--nb/--sections"):
        fit_ss(SMALL, SsFitConfig(), short, short)
    holed = Records([u], [y], 10.0, [True])
    with pytest.raises(ConfigError, match="segment 0, sample 20 is not finite"):
        fit_ss(SMALL, SsFitConfig(), holed, holed)
    with pytest.raises(ConfigError, match="--time-budget"):
        SsFitConfig(time_budget_s=0)
    with pytest.raises(ConfigError, match="nx"):
        SsConfig(nx=0)


def test_runtime_does_not_import_torch():
    code = ("import sys, numpy as np\n"
            "from workbench.models.ss import SsConfig, SsModel, SsScales\n"
            "c = SsConfig(nx=2, na=3, nb=3, hidden=4, encoder_hidden=4, output_hidden=2)\n"
            "w = {k: np.full(s, 0.01) for k, s in c.shapes().items()}\n"
            "m = SsModel(c, SsScales(0, 1, 0, 1), 10.0, w)\n"
            "y = m.simulate(np.ones(50), y_init=np.zeros(50))\n"
            "assert np.all(np.isfinite(y)) and 'torch' not in sys.modules, sorted(sys.modules)\n")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT,
                   env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})


@pytest.fixture(scope="module")
def ws(tmp_path_factory):
    root = tmp_path_factory.mktemp("ss")
    run_cli("acquire", "--plant", "p753", "--rate", "2000", "--excitation", "multisine",
            "--band", "1:100", "--duration", "2", "--seed", "1", "--out", "runs/id.mcap",
            "--workspace", root)
    run_cli("acquire", "--plant", "p753", "--rate", "2000", "--excitation", "multisine",
            "--band", "1:100", "--duration", "1", "--seed", "2", "--out", "runs/test.mcap",
            "--workspace", root)
    run_cli("datasets", "create", "id", "--from", "runs/id.mcap", "--workspace", root)
    return root


def test_cli_trains_saves_loads_and_evaluates(ws):
    run_cli("train", "ss", "--dataset", "id", "--out", "models/ss", "--nx", "3", "--na", "5",
            "--nb", "5", "--hidden", "8", "--sections", "40", "--time-budget", "600",
            "--max-iter", "150", "--workspace", ws, timeout=600)
    model = artifacts.load(ws / "models" / "ss")
    assert model.family == "ss" and model.config.nx == 3
    out = json.loads(run_cli("evaluate", "models/ss", "--log", "runs/test.mcap", "--json",
                             "--workspace", ws).stdout)
    assert out["free_run"]["nrmse"] < 0.05
    report = json.loads((ws / "models" / "ss" / "report.json").read_text())
    assert report["history"] and report["linear_start"]["used"]


@pytest.mark.parametrize("options, message", [
    ({"loss": "one-step"}, "truncated simulation loss"),
    ({"na": 4000}, "beyond 512"),
    ({"l2": 1e-3}, "options not used by this family: --l2"),
])
def test_train_refuses_bad_options_with_a_reason(ws, options, message):
    from workbench.training.run import TrainConfig, train
    from workbench.workspace import Workspace

    with pytest.raises(ConfigError, match=message):
        train(TrainConfig("ss", "id", ws / "models" / "bad", options), Workspace.resolve(ws))
    assert not (ws / "models" / "bad").exists()


def test_search_without_a_budget_is_refused_on_the_command_line(ws):
    proc = run_cli("train", "ss", "--dataset", "id", "--out", "models/bad", "--search", "3",
                   "--workspace", ws, check=False)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        "error: --search needs --search-budget SECONDS: the wall-clock bound on the whole "
        "search (e.g. --search 8 --search-budget 1800)"]


def test_search_candidates_start_from_the_defaults_and_hold_given_options():
    from workbench.training.search import SearchConfig, candidates

    pool = candidates("ss", {"hidden": 8}, SearchConfig(5, 60.0, seed=1))
    assert pool[0] == {"hidden": 8} and len(pool) == 5
    assert all(c["hidden"] == 8 and c["na"] == c["nb"] for c in pool[1:])
    assert len({tuple(sorted(c.items())) for c in pool}) == 5
    assert candidates("ss", {"hidden": 8}, SearchConfig(5, 60.0, seed=1)) == pool
    with pytest.raises(ConfigError, match="--search-budget"):
        SearchConfig(3, None)
    with pytest.raises(ConfigError, match="no search space"):
        candidates("cascade", {}, SearchConfig(2, 10.0))


def test_search_keeps_the_best_validation_free_run_and_reports_every_candidate(ws):
    from workbench.training.run import TrainConfig, train
    from workbench.training.search import SearchConfig
    from workbench.workspace import Workspace

    result = train(TrainConfig("arx", "id", ws / "models" / "arx-search"), Workspace.resolve(ws),
                   search=SearchConfig(4, 120.0, seed=0))
    search = result["report"]["search"]
    scores = [c["val_free_run_rmse"] for c in search["candidates"]]
    assert len(scores) == 4 and search["best"] == int(np.argmin(scores))
    model = artifacts.load(ws / "models" / "arx-search")
    assert (model.config.na, model.config.nb) == (
        search["candidates"][search["best"]]["options"].get("na", 3),
        search["candidates"][search["best"]]["options"].get("nb", 2))


@pytest.mark.parametrize("family, loss, message", [
    ("arx", "simulation", "least squares on the one-step error"),
    ("gru", "one-step", "feeds back no output"),
    ("multistep", "simulation", "np-step prediction error"),
])
def test_loss_is_refused_with_a_reason_where_it_has_no_meaning(ws, family, loss, message):
    from workbench.training.run import TrainConfig, train
    from workbench.workspace import Workspace

    with pytest.raises(ConfigError, match=message):
        train(TrainConfig(family, "id", ws / "models" / "bad", {"loss": loss}),
              Workspace.resolve(ws))


def test_the_runtimes_tanh_is_exact_to_rounding():
    """The free run's tanh builds e^x from its exponent bits and a series: against numpy's,
    across saturation beyond ±20 and at tiny arguments."""
    from workbench.models.ss import _tanh_inplace

    x = np.concatenate([np.linspace(-25, 25, 200_001), [0.0, 1e-300, -1e-12, 700.0, -700.0]])
    h, work = x.copy(), np.empty_like(x)
    _tanh_inplace(h, work, work.view(np.int64))
    assert np.abs(h - np.tanh(x)).max() < 1e-15
