"""GRU feedforward + IFTSMC (`003_…`) on the pk4fyc2 simulator: eq. 9's plant identified from
data, the controller closing the loop around the GRU at the paper's 1 kHz with the GRU at the
10 kHz it was identified at, its ablations, and what it refuses."""

import json

import numpy as np
import pytest
from conftest import run_main as run_cli  # in this process: no command here needs its own

from workbench.logs import read_log
from workbench.models import artifacts
from workbench.models.second_order import fit_second_order
from workbench.training.gru_fit import replay, smooth


def test_the_second_order_fit_recovers_a_linear_plant():
    rate = 10_000.0
    t = np.arange(40_000) / rate
    x = sum(a * np.sin(2 * np.pi * f * t + p) for a, f, p in [(5, 1.3, 0), (2, 17, 1), (1, 90, 2)])
    v = sum(a * 2 * np.pi * f * np.cos(2 * np.pi * f * t + p)
            for a, f, p in [(5, 1.3, 0), (2, 17, 1), (1, 90, 2)])
    acc = sum(-a * (2 * np.pi * f) ** 2 * np.sin(2 * np.pi * f * t + p)
              for a, f, p in [(5, 1.3, 0), (2, 17, 1), (1, 90, 2)])
    m, b, k = 2e-5, 3e-3, 4.0
    u = m * acc + b * v + k * x + 7.0
    fit = fit_second_order([(x, u)], rate, smoothing_s=2e-4)
    assert fit.k_over_d == pytest.approx(k, rel=1e-3)
    assert fit.b_over_d == pytest.approx(b, rel=0.02)
    assert fit.m_over_d == pytest.approx(m, rel=0.05)
    assert fit.r2 > 0.999
    with pytest.raises(ValueError, match="not physical"):
        fit_second_order([(x, -u)], rate)


def test_the_inverse_grus_material_is_the_smoothed_path_replayed_faster():
    x = np.sin(np.linspace(0.0, 2 * np.pi, 1001))
    y = 3.0 * x + 1.0  # a command that is a function of the path
    fast_x, fast_y = replay(x, y, 4.0)
    assert fast_x.size == 250  # a quarter of the samples: the same path four times as fast
    np.testing.assert_allclose(fast_x, x[::4][:250], atol=1e-12)
    np.testing.assert_allclose(fast_y, 3.0 * fast_x + 1.0, atol=1e-12)  # the path is kept
    slow_x, _ = replay(x, y, 0.5)
    assert slow_x.size == 2000 and np.max(np.abs(np.diff(slow_x))) < 0.51 * np.max(np.abs(np.diff(x)))
    ramp = np.arange(200.0)
    np.testing.assert_allclose(smooth(ramp, 11)[20:-20], ramp[20:-20], atol=1e-9)  # odd: no lag
    np.testing.assert_allclose(smooth(ramp, 10)[20:-20], ramp[19:-21], atol=1e-9)  # even: 1 late
    noisy = x + np.random.default_rng(0).normal(0.0, 0.01, x.size)
    # a triangular window over 19 samples: the noise's RMS falls to about a third
    assert np.std(smooth(noisy, 10)[20:-20] - x[19:-21]) < 0.4 * 0.01


@pytest.fixture(scope="module")
def ws(tmp_path_factory):
    root = tmp_path_factory.mktemp("iftsmc")
    run_cli("acquire", "--plant", "pk4fyc2", "--excitation", "triangle", "--frequency", "1",
            "--duration", "4", "--rate", "10000", "--seed", "22", "--out", "runs/pk.mcap",
            "--workspace", root)
    run_cli("datasets", "create", "pk", "--from", "runs/pk.mcap", "--workspace", root)
    run_cli("train", "gru", "--inverse", "--dataset", "pk", "--hidden", "8", "--max-iter", "300",
            "--window", "256", "--burn-in", "64", "--out", "models/gru", "--workspace", root,
            timeout=600)
    return root


def _trial(ws, controller, *extra, check=True):
    return run_cli("trial", "--plant", "pk4fyc2", "--controller", controller, "--model",
                   "models/gru", "--reference", "sine", "--frequency", "1", "--amplitude", "17",
                   "--offset", "19", "--duration", "1", "--rate", "1000", "--seed", "3",
                   "--out", f"runs/{controller}.mcap", "--force", "--json", *extra,
                   "--workspace", ws, check=check, timeout=300)


def test_the_inverse_gru_records_the_plant_of_eq_9(ws):
    model = artifacts.load(ws / "models" / "gru")
    plant = model.second_order
    # a cycled stage's loop: 38.5 um over 150 V, so about 3.9 V per um of stiffness over gain
    assert 3.0 < plant["k_over_d"] < 5.0 and plant["b_over_d"] >= 0 and plant["r2"] > 0.9


def test_iftsmc_closes_the_loop_around_the_gru_feedforward(ws):
    ff = json.loads(_trial(ws, "feedforward").stdout)
    smc = json.loads(_trial(ws, "iftsmc").stdout)
    assert smc["status"] == "completed"
    ff_true, smc_true = ff["metrics_true"]["rmse"], smc["metrics_true"]["rmse"]
    # measured on the true position: feedforward 2.31 um; iftsmc 0.045, 0.154 and 0.90 um in
    # three runs of this test on 2026-12-16 (tiny GRU, 4 s record; the spread — the tuner on
    # this small model — is not understood; with the check's 32 units and 12 s, 0.009 um)
    assert smc_true < ff_true / 2  # the sliding mode removes what the GRU gets wrong
    frame = read_log(ws / "runs" / "iftsmc.mcap").frame()
    for channel in ("ctl.surface", "ctl.u_ann", "ctl.u_eq", "ctl.u_sw", "ctl.integral"):
        assert np.isfinite(frame[channel].to_numpy()).all()
    u = frame["command"].to_numpy()
    assert u.min() >= 0.0 and u.max() <= 150.0  # 003_…'s saturation, 0–150 V


def test_iftsmc_ablations_and_refusals(ws):
    gains = ["--set", "tune=false", "--set", "alpha=40", "--set", "lam=4000", "--set", "K=90",
             "--set", "beta=0.001"]  # fixed: no tuning in the ablation
    full = json.loads(_trial(ws, "iftsmc", *gains).stdout)
    no_eq = json.loads(_trial(ws, "iftsmc", *gains, "--set", "equivalent=false").stdout)
    no_ff = json.loads(_trial(ws, "iftsmc", *gains, "--set", "feedforward=false",
                              check=False).stdout)
    assert {full["status"], no_eq["status"]} == {"completed"}
    e_full, e_eq, e_ff = (d["metrics_true"]["rmse"] for d in (full, no_eq, no_ff))
    # measured with these gains (far from the tuner's for p/q = 3/2): 1.13, 2.84, 26.4 um
    assert e_eq > 1.5 * e_full  # u_eq (eq. 9's plant) carries what the GRU leaves
    # the GRU's feedforward carries the hysteresis: without it the error is ten times larger,
    # or swings out until the loop's oscillation detector stops the trial
    assert (no_ff["status"] == "completed" and e_ff > 10 * e_full) or (
        no_ff["status"] == "diverged" and "oscillates" in no_ff["reason"]), no_ff["status"]
    out = ws / "runs" / "fixed.mcap"
    fixed = run_cli("trial", "--plant", "pk4fyc2", "--controller", "iftsmc", "--model",
                    "models/gru", "--reference", "sine", "--frequency", "1", "--amplitude", "17",
                    "--offset", "19", "--duration", "1", "--rate", "1000", "--seed", "3",
                    "--set", "tune=false", "--set", "K=5", "--set", "beta=0.001", "--out",
                    "runs/fixed.mcap", "--json", "--workspace", ws, check=False, timeout=300)
    assert fixed.returncode in (0, 3) and out.exists()  # a diverged trial keeps its log too
    bad = run_cli("trial", "--plant", "pk4fyc2", "--controller", "iftsmc", "--model",
                  "models/gru", "--reference", "sine", "--frequency", "1", "--amplitude", "5",
                  "--offset", "19", "--duration", "0.1", "--rate", "3000", "--out",
                  "runs/bad.mcap", "--workspace", ws, check=False)
    assert bad.returncode == 2 and "must divide" in bad.stderr
    bad = run_cli("trial", "--plant", "pk4fyc2", "--controller", "iftsmc", "--reference",
                  "sine", "--frequency", "1", "--amplitude", "5", "--offset", "19",
                  "--duration", "0.1", "--out", "runs/bad.mcap", "--workspace", ws, check=False)
    assert bad.returncode == 2 and "GRU inverse" in bad.stderr
