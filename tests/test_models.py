"""Model families: fast paths against their torch twins, Jacobians, LM, artifacts."""

import pickle

import numpy as np
import pytest
import torch

from workbench.errors import LogFormatError
from workbench.models import artifacts
from workbench.models import narmax_kernels as NK
from workbench.models.arx import ArxConfig, ArxModel
from workbench.models.features import Scales
from workbench.models.gru import GruConfig, GruModel, GruScales, features
from workbench.models.narmax import NarmaxConfig, NarmaxModel, initial_theta
from workbench.training.torch_models import TorchGru, TorchNarmax, gru_from_torch
from workbench.training.adam import AdamConfig, train_adam
from workbench.training.lm import levenberg_marquardt


def _signals(n=2000, seed=0):
    rng = np.random.default_rng(seed)
    u = 50 + 30 * np.sin(np.arange(n) * 0.01) + rng.normal(0, 1, n)
    return u, 0.1 * u + rng.normal(0, 0.01, n)


def _narmax(form="hysteretic", taus=(0.1, 1.0), seed=1):
    u, y = _signals()
    cfg = NarmaxConfig(form=form, creep_taus_s=taus)
    theta = initial_theta(cfg, seed)
    theta[theta.size - len(taus):] = 0.02
    theta[cfg.hidden * cfg.lags().width + cfg.hidden:][:cfg.hidden] = 0.3
    return NarmaxModel(cfg, Scales.fit(u, y), 1e4, theta), u, y


@pytest.mark.parametrize("form,taus", [("hysteretic", (0.1, 1.0)), ("paper", ())])
def test_narmax_fast_path_reproduces_torch(form, taus):
    model, u, y = _narmax(form, taus)
    fast = model.simulate(u, y_init=y)
    net = TorchNarmax(model)
    s, na = model.scales, model.config.na
    X = torch.as_tensor(model.lags.exogenous(u, s))[None, na:]
    Yn = (y - s.y_mean) / s.y_std
    ca = model.kernel_args()[-1]
    Z = NK.creep_states(np.ascontiguousarray(Yn[:na]), model.creep_gains, ca,
                        np.full(ca.size, Yn[0]))
    hist = Yn[:na] - (Z @ model.creep_gains if taus else 0)
    with torch.no_grad():
        ref = net(X, torch.as_tensor(hist[::-1].copy())[None], torch.as_tensor(Z[-1])[None])
    ref = ref[0].numpy() * s.y_std + s.y_mean
    assert np.max(np.abs(ref - fast[na:]) / np.abs(ref)) < 1e-9


def test_narmax_jacobian_matches_finite_differences():
    model, u, y = _narmax()
    s = model.scales
    Yn = (y - s.y_mean) / s.y_std
    ca = model.kernel_args()[-1]
    Z = NK.creep_states(Yn, model.creep_gains, ca, np.full(ca.size, Yn[0]))
    X = model.lags.exogenous(u, s)
    starts, L = np.array([0, 900], dtype=np.int64), 300
    rows = 2 * (L - model.config.na)
    out, J = np.empty(rows), np.empty((rows, model.theta.size))
    NK.simulate(model.theta, *model.kernel_args(), X, Yn, Z, starts, L, True, out, J)
    for i in (0, 7, 40, model.theta.size - 1):
        th = model.theta.copy()
        th[i] += 1e-6
        out2 = np.empty(rows)
        NK.simulate(th, *model.kernel_args(), X, Yn, Z, starts, L, False, out2, J[:1])
        fd = (out2 - out) / 1e-6
        assert np.max(np.abs(fd - J[:, i])) <= 1e-4 * np.max(np.abs(J[:, i])) + 1e-9


def test_a_constant_input_is_an_equilibrium_of_the_hysteretic_form():
    model, u, y = _narmax(taus=())
    held = model.simulate(np.full(500, 60.0), y_init=np.full(5, 6.3))
    assert np.ptp(held) < 1e-12  # any constant (u, y) inside a loop stays put


def test_gru_fast_path_reproduces_torch():
    torch.manual_seed(0)
    net = TorchGru(8).double()
    u, y = _signals(500)
    scales = GruScales.fit(u, y)
    model = gru_from_torch(GruConfig(hidden=8), scales, 1e4, net)
    with torch.no_grad():
        ref = net(torch.as_tensor(features(u, scales))[None])[0].numpy()
    ref = ref * scales.y_std + scales.y_mean
    assert np.max(np.abs(model.simulate(u) - ref) / np.abs(ref)) < 1e-9


def test_levenberg_marquardt_recovers_a_known_model():
    t = np.linspace(0, 5, 200)
    truth = np.array([2.0, 0.7, 0.3])
    data = truth[0] * np.exp(-truth[1] * t) + truth[2]

    def residuals(theta, want_jac):
        e = theta[0] * np.exp(-theta[1] * t) + theta[2] - data
        if not want_jac:
            return e, None
        J = np.stack([np.exp(-theta[1] * t), -theta[0] * t * np.exp(-theta[1] * t),
                      np.ones_like(t)], axis=1)
        return e, J

    result = levenberg_marquardt(np.array([1.0, 2.0, 0.0]), residuals, max_iter=200)
    assert np.allclose(result.theta, truth, atol=1e-6)
    costs = [h["cost"] for h in result.history]
    assert all(b <= a for a, b in zip(costs, costs[1:]))  # a step is taken only if it helps


def test_a_diverging_adam_run_stops_and_keeps_its_best_checkpoint():
    net = torch.nn.Linear(1, 1)
    calls = {"n": 0}

    def loss(gen):
        calls["n"] += 1
        value = (net.weight - 1.0).pow(2).sum()
        return value * (np.nan if calls["n"] > 30 else 1.0)

    def validate():
        with torch.no_grad():
            return float((net.weight - 1.0).pow(2).sum())

    report = train_adam(net, loss, validate, AdamConfig(max_iter=100, eval_every=10, lr=0.05))
    assert "diverged at iteration 31" in report["diverged"]
    assert 0 < report["best_iteration"] <= 30 and torch.isfinite(net.weight).all()


def test_artifact_round_trip_and_a_crafted_pickle_is_refused(tmp_path):
    model, u, y = _narmax()
    artifacts.save(model, tmp_path / "m", dataset={"id": "x@v1", "columns": {}}, report={})
    loaded = artifacts.load(tmp_path / "m")
    assert np.array_equal(loaded.simulate(u, y_init=y), model.simulate(u, y_init=y))
    arx = ArxModel.fit(config=ArxConfig(), segments=[(u, y)], rate_hz=1e4)
    artifacts.save(arx, tmp_path / "a", dataset={"id": "x@v1", "columns": {}}, report={})
    assert np.allclose(artifacts.load(tmp_path / "a").simulate(u, y_init=y),
                       arx.simulate(u, y_init=y))

    class Exploit:
        def __reduce__(self):
            return (print, ("pwned",))

    with open(tmp_path / "m" / "weights.npz", "wb") as f:  # a pickle where the weights were
        pickle.dump({"theta": Exploit()}, f, protocol=2)
    with pytest.raises(LogFormatError, match="SHA-256 differs"):
        artifacts.load(tmp_path / "m")
    torch.save({"theta": torch.zeros(3)}, tmp_path / "a" / "weights.pt")  # a stray weight file
    with pytest.raises(LogFormatError, match="does not list"):
        artifacts.load(tmp_path / "a")


def _recrafted(folder, **arrays):
    """``folder``'s model with ``arrays`` swapped in and model.json re-hashed to match, as a
    careful attacker (or a broken exporter) would leave it."""
    import json

    from workbench.models.integrity import listing

    doc = json.loads((folder / "model.json").read_text())
    with np.load(folder / "weights.npz") as npz:
        weights = {k: npz[k] for k in npz.files}
    weights.update(arrays)
    np.savez(folder / "weights.npz", **weights)
    doc["files"] = listing(folder, ["weights.npz", "report.json"])
    doc["arrays"] = {k: {"shape": list(v.shape), "dtype": "float64"} for k, v in weights.items()}
    (folder / "model.json").write_text(json.dumps(doc))
    return doc


def test_a_crafted_model_folder_is_refused_before_any_kernel_runs(tmp_path):
    """A one-element theta (a kernel would read out of bounds), a flipped exponent bit, a
    changed model.json: each refused with what differs; a whole folder still loads."""
    import json
    import shutil

    model, u, y = _narmax()
    good = artifacts.save(model, tmp_path / "good", dataset={"id": "x@v1"}, report={})
    for name, change, message in [
            ("short", lambda f: _recrafted(f, theta=np.zeros(1)), "its config needs"),
            ("nan", lambda f: _recrafted(f, theta=np.full(model.theta.size, np.nan)),
             "non-finite"),
            ("flip", lambda f: (f / "weights.npz").write_bytes(
                _flip((f / "weights.npz").read_bytes())), "SHA-256 differs"),
            ("extra", lambda f: _edit(f, lambda d: d.update(surprise=1) or
                                      d["config"].update(bogus=1)), "not a valid narmax"),
            ("missing", lambda f: _edit(f, lambda d: d.pop("scales")), "missing key"),
            ("gone", lambda f: (f / "report.json").unlink(), "missing")]:
        folder = tmp_path / name
        shutil.copytree(good, folder)
        change(folder)
        with pytest.raises(LogFormatError, match=message):
            artifacts.load(folder)
    assert np.array_equal(artifacts.load(good).theta, model.theta)
    assert json.loads((good / "model.json").read_text())["format"] == artifacts.FORMAT


def _flip(data: bytes) -> bytes:
    """Flip one bit in the last float of an uncompressed .npz (an exponent bit, likely)."""
    b = bytearray(data)
    b[len(b) // 2] ^= 0x40
    return bytes(b)


def _edit(folder, change):
    import json

    doc = json.loads((folder / "model.json").read_text())
    change(doc)
    (folder / "model.json").write_text(json.dumps(doc))
