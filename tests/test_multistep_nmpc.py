"""The delay-robust multi-step NMPC of `000_…` on the delayed 250 Hz preset: the reading's
latency and stale samples are found in the record, the kernel is the identified network with
its exact Jacobian, the causal structure gives the stage's own sensitivities, the EKF trusts
the model when the reading goes stale but not for longer than its horizon, and the controller
puts the *stage* on the reference.

One small model serves every test (20 s of the check's multisine, 60 LM iterations: seconds).
Bounds carry the value measured when they were written."""

import json

import numpy as np
import pytest
from conftest import run_main as run_cli  # in this process: no command here needs its own

from workbench.composition import make_plant
from workbench.control.base import Limits
from workbench.control.multistep import MultistepConfig, MultistepNmpc
from workbench.control.multistep_kernels import forward, solve
from workbench.excitation import Range, make_excitation, prepare
from workbench.loop import closed_loop
from workbench.models import artifacts
from workbench.models.lagged import multistep_config
from workbench.training.lagged_fit import (LaggedFitConfig, fit_lagged, identify_latency,
                                           stale_readings)
from workbench.training.records import Records

RATE = 250.0


def _record(plant_name: str, seconds: float, seed: int) -> dict:
    plant = make_plant(plant_name)
    info = plant.info
    e = prepare(make_excitation("multisine", band_hz=(0.2, 20.0)),
                limits=Range(info.command_min_v, info.command_max_v), rate_hz=RATE,
                duration_s=seconds, seed=seed, plant=plant_name)
    plant.reset(seed)
    return plant.simulate(e.render(rate_hz=RATE, duration_s=seconds, seed=seed))


@pytest.fixture(scope="module")
def data():
    return _record("selfsensing250", 20.0, 21)


@pytest.fixture(scope="module")
def model(data):
    u, y = data["command"], data["displacement"]
    n = u.size
    train = Records([u[:int(0.75 * n)]], [y[:int(0.75 * n)]], RATE, [True])
    val = Records([u[int(0.75 * n):]], [y[int(0.75 * n):]], RATE, [False])
    m, report = fit_lagged(multistep_config(na=3, nb=2, horizon=3), LaggedFitConfig(lm_iter=60),
                           train, val)
    m.report = report
    return m


def test_the_latency_and_the_stale_readings_are_found_in_the_record(data):
    u, y, x = data["command"], data["displacement"], data["true_displacement"]
    assert identify_latency(Records([u], [y], RATE, [True])) == 1  # the reading is x(k−1)
    assert identify_latency(Records([u], [x], RATE, [True])) == 0  # the stage itself: none
    stale = stale_readings(u, y)
    truly = np.zeros(y.size, bool)
    truly[2:] = np.abs(y[2:] - x[:-2]) < np.abs(y[2:] - x[1:-1])  # closer to x(k−2) than x(k−1)
    # measured: 12 % flagged, 99 % of them truly two periods old, 83 % of those found
    assert 0.10 < stale.mean() < 0.17
    assert truly[stale].mean() > 0.95 and stale[truly].mean() > 0.75


def test_the_kernel_is_the_network_and_its_jacobian_is_exact(data, model):
    assert model.config.meta["nk"] == 1 and model.report["rows_dropped_stale"] > 0
    u, y = data["command"], data["displacement"]
    X, _ = model.rows({"command": u, "displacement": y})
    inc = model.forward(X)
    net = model.kernel_net()
    first = model.config.span
    for j in (300, 1700, 3100):
        yh, uh, U = y[j - np.arange(3)].copy(), u[j - np.arange(4)].copy(), u[j + 1:j + 3].copy()
        f, Jf = np.empty(3), np.empty((3, 2))
        g = forward(*net, yh, uh, U, f, Jf)
        np.testing.assert_allclose(f, y[j] + inc[j - first], rtol=0, atol=1e-12)
        for i in range(2):
            U2 = U.copy()
            U2[i] += 1e-6  # the increments here are 0.1–2 V: no |Δu| kink within 1e-6
            f2 = np.empty(3)
            forward(*net, yh, uh, U2, f2, np.empty((3, 2)))
            np.testing.assert_allclose((f2 - f) / 1e-6, Jf[:, i], rtol=1e-4, atol=1e-7)
        yh2 = yh.copy()
        yh2[0] += 1e-6
        f2 = np.empty(3)
        forward(*net, yh2, uh, U, f2, np.empty((3, 2)))
        assert (f2[0] - f[0]) / 1e-6 == pytest.approx(g, rel=1e-4, abs=1e-7)
        R = f[1:] + 0.3  # a reference the current guess misses
        out = np.empty(4)
        solve(*net, yh, uh, U, R, 1, uh[0], 0.01, 1e-3, 0.0, 60.0, 5, 1e-12, out)
        assert out[1] < 0.1 * out[0] and 0.0 <= U.min() and U.max() <= 60.0


def test_the_horizon_has_the_stages_sensitivities(data, model):
    """The stage moves 0.17–0.21 µm per V within the period (measured on the simulator by
    perturbing one command); the reading shows it a period later."""
    u, y = data["command"], data["displacement"]
    net = model.kernel_net()
    J = []
    for j in range(400, 4500, 37):
        f, Jf = np.empty(3), np.empty((3, 2))
        forward(*net, y[j - np.arange(3)].copy(), u[j - np.arange(4)].copy(),
                u[j + 1:j + 3].copy(), f, Jf)
        J.append(Jf.copy())
    J = np.mean(J, axis=0)
    assert np.all(J[0] == 0.0)  # ŷ(k) is the stage's position now: no decision moves it
    assert J[1, 1] == 0.0  # nor does u(k+1) move ŷ(k+1)
    # measured: 0.18 and 0.16 µm/V (0.09, and 0.02 on the non-causal u(k+1), without the masks)
    assert 0.13 < J[1, 0] < 0.25 and 0.13 < J[2, 1] < 0.25


def test_the_ekf_trusts_the_model_when_the_reading_goes_stale(model):
    ctl = MultistepNmpc(model, Limits(0.0, 60.0), MultistepConfig(noise_um=0.003))
    ctl.reset(measurement=5.0, command=20.0)
    ctl.pred = 5.1  # the model expects the next reading 0.1 µm up …
    fused = ctl._fuse(5.0)  # … and it did not move: stale
    assert ctl.internals["r_noise"] > 0.5 and fused == pytest.approx(5.1, abs=1e-3)
    ctl.reset(measurement=5.0, command=20.0)
    ctl.pred = 5.1
    fused = ctl._fuse(5.13)  # it moved, 30 nm more than predicted: believed, mostly
    assert ctl.internals["r_noise"] < 1e-3 and 5.11 < fused < 5.13


def test_a_model_that_drifted_is_pulled_back_to_the_readings(model):
    """The stage sits still at 5.0 µm; the model's estimate has drifted to 5.4 µm. Eq. 27 reads
    the gap as a missing move, so every reading looks stale: without the bound the estimate
    stays on the model for good (at 1 Hz on the check's model: a 0.4 µm offset for 60
    periods). With it, the reading is fused after the horizon's 3 periods."""
    def estimates(**options):
        ctl = MultistepNmpc(model, Limits(0.0, 60.0), MultistepConfig(noise_um=0.003, **options))
        ctl.reset(measurement=5.0, command=20.0)
        out = []
        for _ in range(8):
            ctl.pred = 5.4  # the model's one-step prediction: where it believes the stage is
            out.append(ctl._fuse(5.0))
        return np.array(out)

    bounded, unbounded = estimates(), estimates(max_stale=10**6)
    assert np.all(np.abs(unbounded - 5.4) < 1e-3)
    assert np.all(np.abs(bounded[:3] - 5.4) < 1e-3) and abs(bounded[3] - 5.0) < 0.05


def _track(model, f_hz: float, **options) -> float:
    """True RMSE of 4 sin(2πft − π/2) + 6 µm over 2 s (its trough reachable: the cycled
    stage sits at 1.4 µm at 0 V) after a 0.2 s ramp, seed 3."""
    plant = make_plant("selfsensing250")
    rest = plant.reset(3)
    t = np.arange(1, 501) / RATE
    track = 4 * np.sin(2 * np.pi * f_hz * t - np.pi / 2) + 6
    ref = np.concatenate([np.linspace(rest.displacement_um, track[0], 50), track])
    config = MultistepConfig(noise_um=0.003, **options)
    res = closed_loop(plant, MultistepNmpc(model, Limits.of(plant.info), config), ref, seed=3)
    assert res.status == "completed"
    e = res.columns["reference"][51:] - res.columns["true_displacement"][51:]
    return float(np.sqrt(np.mean(e ** 2)))


def test_the_stage_tracks_through_the_late_and_stale_readings(model):
    # measured with this small model: 1 Hz 0.018 µm, 5 Hz 0.042 µm (one period of lag would
    # cost 0.071 and 0.36 µm); without the EKF the stale readings shake the loop (2.5 µm at 5 Hz)
    one, five = _track(model, 1), _track(model, 5)
    assert one < 0.035 and five < 0.08
    assert _track(model, 5, ekf=False) > 4 * five


def test_a_trial_logs_the_stage_estimate_and_refuses_a_missing_model(model, tmp_path):
    artifacts.save(model, tmp_path / "models" / "ms", report={},
                   dataset={"id": "ss@v1", "rate_hz": RATE, "ranges": {"displacement": [0, 12]}})
    out = run_cli("trial", "--plant", "selfsensing250", "--controller", "nmpc-multistep",
                  "--model", "models/ms", "--reference", "sine", "--frequency", "2",
                  "--amplitude", "3", "--offset", "6", "--duration", "1", "--seed", "1",
                  "--out", "runs/ms.mcap", "--json", "--workspace", tmp_path)
    result = json.loads(out.stdout)
    assert result["status"] == "completed" and result["controller"]["latency_periods"] == 1
    assert result["controller"]["config"]["c_r1"] == pytest.approx(0.003 ** 2 + 1e-6 / 12)
    assert result["controller"]["config"]["max_stale"] == 3  # the horizon, resolved
    assert result["metrics_true"]["rmse"] < 0.03  # measured 0.012 µm
    bad = run_cli("trial", "--plant", "selfsensing250", "--controller", "nmpc-multistep",
                  "--reference", "sine", "--frequency", "1", "--amplitude", "4", "--offset",
                  "5", "--duration", "0.1", "--out", "runs/x.mcap", "--workspace", tmp_path,
                  check=False)
    assert bad.returncode == 2 and "multistep" in bad.stderr
