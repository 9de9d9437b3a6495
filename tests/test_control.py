"""Controllers: the NMPC's derivatives and Algorithm 2, the PID tuner, closed-loop tracking on
the p753 simulator, and trial logs that end safely."""

import json

import numpy as np
import pytest
from conftest import P753_NARMAX, shared_workspace
from conftest import run_main as run_cli  # in this process: no command here needs its own

from workbench.composition import make_plant
from workbench.control import nmpc_kernels as K
from workbench.control.base import Limits
from workbench.control.pid import PidConfig, PidController
from workbench.logs import read_log
from workbench.loop import closed_loop
from workbench.models import narmax_kernels as NK
from workbench.models import narmax_runtime as R
from workbench.models.features import Scales
from workbench.models.narmax import NarmaxConfig, NarmaxModel, initial_theta
from workbench.models.narmax_runtime import NarmaxState
from workbench.loop import settling
from workbench.tuning.pid import autotune_pid_iae


@pytest.fixture(params=["hysteretic", "paper"])
def state(request):
    """A NARMAX model with random weights and creep gains, at a state with history."""
    config = NarmaxConfig(form=request.param, na=3, nb=2)
    theta = initial_theta(config, seed=3)
    rng = np.random.default_rng(4)
    theta[-3:] = [0.02, 0.01, 0.03]
    theta[config.hidden * config.lags().width + config.hidden:][:config.hidden] = \
        rng.normal(0, 0.5, config.hidden)
    model = NarmaxModel(config, Scales(50.0, 15.0, 6.0, 2.0, 0.3, 0.02), 10_000.0, theta)
    st = NarmaxState(model)
    st.reset(0.5, 10.0)
    for k in range(30):
        st.measured(0.5 + 0.01 * k)
        st.commanded(10.0 + 0.3 * k)
    st.measured(0.8)
    return st


def _predict(st, U, want):
    n2, nu = 7, U.size
    y, dY, d2 = np.zeros(n2), np.zeros((n2, nu)), np.zeros((n2, nu, nu))
    R.predict(*st.args(), st.hist, st.z, st.upast, U, n2, want, y, dY, d2,
              R.workspace(st.na, st.ca.size, st.D, nu, n2, st.upast.size))
    return y, dY, d2


def test_nmpc_predictor_is_the_model_and_its_derivatives_are_exact(state):
    st, U = state, np.random.default_rng(5).normal(0.2, 0.3, 5)
    y, dY, d2 = _predict(st, U, 2)
    m = st.model
    H, D, na, A, skip, eq, static, osc, ca = m.kernel_args()
    u = np.concatenate([st.upast[::-1], st.upast[0] + np.cumsum(np.r_[U, np.zeros(2)])])
    X = m.lags.exogenous(u, m.scales)[st.upast.size:]
    # the same free run by the fitting kernel, from the same state: na initial samples whose
    # creep-free values are the lags (newest last) and whose creep states are the current ones
    Z0 = np.tile(st.z, (na + 7, 1))
    Y0 = np.zeros(na + 7)
    Y0[:na] = st.hist[::-1] + Z0[:na] @ m.creep_gains
    Xs = np.vstack([np.zeros((na, X.shape[1])), X[:7]])
    ref = np.empty(7)
    NK.simulate(m.theta, H, D, na, A, skip, eq, static, osc, ca, Xs, Y0, Z0,
                np.zeros(1, np.int64), na + 7, False, ref, np.empty((1, 1)))
    np.testing.assert_allclose(y, ref, rtol=0, atol=1e-12)  # eq. 12 is the model's recursion
    eps = 1e-6
    E = np.eye(U.size) * eps
    fd = np.stack([(_predict(st, U + E[i], 0)[0] - _predict(st, U - E[i], 0)[0]) / (2 * eps)
                   for i in range(U.size)], axis=1)
    fd2 = np.stack([(_predict(st, U + E[i], 1)[1] - _predict(st, U - E[i], 1)[1]) / (2 * eps)
                    for i in range(U.size)], axis=2)
    np.testing.assert_allclose(dY, fd, atol=1e-7 * np.abs(dY).max())
    np.testing.assert_allclose(d2, fd2, atol=1e-6 * np.abs(d2).max() + 1e-12)
    assert np.all(dY[0, 1:] == 0) and np.all(dY[1, 2:] == 0)  # causal


def test_algorithm2_lowers_the_criterion_within_its_iteration_cap(state):
    st = state
    target = _predict(st, np.full(7, 0.5), 0)[0]
    at_truth = 0.01 * 7 * (0.5 / st.s.u_std) ** 2  # J at the U that made the target
    for max_iter, bound in ((1, None), (5, at_truth)):
        ints, floats = K.pack(st, 0, max_iter, 0.01, 0.0, 1e12)
        U, yhat, out = np.zeros(7), np.zeros(7), np.array([0, 0, 1e-3, 0, 0.0])
        J0 = float(np.sum((target - _predict(st, U, 0)[0]) ** 2))
        K.solve(st.theta, st.Wh, st.ca, ints, floats, st.hist, st.z, st.upast, target, U,
                yhat, out)
        assert out[1] <= max_iter and out[4] >= 1
        assert out[0] < (0.5 * J0 if bound is None else bound)
        np.testing.assert_allclose(yhat, _predict(st, U, 0)[0], atol=1e-12)


def _criterion(st, R, U, n1, rho):
    """`001_…` eq. 11 in the normalised coordinates, in plain numpy from an independent
    prediction: Σ_{j≥n1} (r − ŷ)² + ρ Σ (Δu/σu)²."""
    yhat = _predict(st, U, 0)[0]
    return float(np.sum((R[n1:] - yhat[n1:]) ** 2) + rho * np.sum((U / st.s.u_std) ** 2))


def test_algorithm2_minimises_eq11_with_its_move_suppression_term(state):
    """The J that Algorithm 2 reports, accepts steps on and stops at is eq. 11 with its ρ term:
    the value equals a plain-numpy evaluation at the returned U, no small move lowers it, and a
    larger ρ buys a smaller move for a larger tracking error."""
    st = state
    R = _predict(st, np.full(7, 0.5), 0)[0] + 0.3  # beyond what holding still gives
    solved = {}
    for r in (0.5, 2.0):
        ints, floats = K.pack(st, 1, 30, r, 0.0, 1e12)
        U, yhat, out = np.zeros(7), np.zeros(7), np.array([0, 0, 1e-3, 0, 0.0])
        K.solve(st.theta, st.Wh, st.ca, ints, floats, st.hist, st.z, st.upast, R, U, yhat, out)
        J = _criterion(st, R, U, 1, r)
        # the ρ term is a sizeable part of J here (measured: 7–27 % over both forms and ρ),
        # so leaving it out of the reported value misses by far more than the tolerance
        assert r * np.sum((U / st.s.u_std) ** 2) > 0.05 * J
        assert out[0] == pytest.approx(J, rel=1e-9)
        for i in range(7):  # a local minimum of eq. 11 itself
            for h in (1e-3, -1e-3):
                V = U.copy()
                V[i] += h * st.s.u_std
                assert _criterion(st, R, V, 1, r) >= J - 1e-12
        solved[r] = U, float(np.sum((R[1:] - yhat[1:]) ** 2))
    (u1, e1), (u4, e4) = solved[0.5], solved[2.0]
    assert np.sum(u4 ** 2) < 0.9 * np.sum(u1 ** 2) and e4 > e1


def test_the_creep_bank_takes_in_a_step_as_its_closed_form():
    """y = y_nc + Σ c_i z_i, z_i(k) = a_i z_i(k−1) + (1 − a_i) y_nc(k): a creep-free step of
    height h from rest puts z_i(k) = h (1 − a_i^(k+1)). Fed the output that step makes, the
    state's inversion (the NMPC's intake of each measurement) and the fitting kernel's
    `creep_states` must give back the step and the closed-form creep states."""
    config = NarmaxConfig(form="hysteretic", na=3, nb=2, creep_taus_s=(0.002, 0.02, 0.2))
    theta = initial_theta(config, seed=3)
    theta[-3:] = [0.05, 0.03, 0.08]
    model = NarmaxModel(config, Scales(50.0, 15.0, 6.0, 2.0, 0.3, 0.02), 10_000.0, theta)
    st = NarmaxState(model)
    st.reset(st.denormalise(0.0), 10.0)
    ca, c, h, n = st.ca, model.creep_gains, 1.5, 400
    k = np.arange(n)
    Z = h * (1.0 - ca[None, :] ** (k[:, None] + 1))  # (n, nc)
    Yn = h + Z @ c  # the output the step makes, normalised
    assert 0.02 < (Yn[-1] - Yn[0]) / h < 0.2  # the creep is visible: it rises 2–20 %
    for j in range(n):
        st.measured(st.denormalise(Yn[j]))
        assert st.hist[0] == pytest.approx(h, abs=1e-9)
        np.testing.assert_allclose(st.z, Z[j], atol=1e-9)
    np.testing.assert_allclose(NK.creep_states(Yn, c, ca, np.zeros(ca.size)), Z, atol=1e-9)


def _filtered(truth, predicts, sigma, seed=0):
    """Run the filtered state's estimator on ``truth`` seen through white noise ``sigma``; the
    model predicts the next sample as ``predicts(estimate)``. Returns estimates and gains."""
    from workbench.control import nmpc_filter as F
    from workbench.control.nmpc_filter import state_vector, update
    noise = np.random.default_rng(seed).normal(0.0, sigma, truth.size)
    dist = state_vector(2.0, truth[0], noise=sigma)
    est, gain = np.empty(truth.size), np.empty(truth.size)
    for k in range(truth.size):
        est[k] = update(dist, truth[k] + noise[k])
        gain[k] = dist[F.ALPHA]
        dist[F.PREDICTED] = predicts(est[k])
    return est, gain


def test_the_filtered_state_averages_noise_and_follows_what_the_model_misses():
    sigma, n = 1.0, 6000
    # a perfect model: the gain falls to its floor and the estimate beats the sensor 3×
    still = np.zeros(n)
    est, gain = _filtered(still, lambda e: e, sigma)
    assert gain[-1] == pytest.approx(0.05) and np.sqrt(np.mean(est[n // 2:] ** 2)) < sigma / 3
    # a ramp the model does not know of: the bias term takes it up, no standing lag (α–β)
    ramp = 0.2 * np.arange(n)
    est, gain = _filtered(ramp, lambda e: e, sigma)
    assert abs(np.mean((est - ramp)[n // 2:])) < 0.1 * sigma
    assert np.sqrt(np.mean((est - ramp)[n // 2:] ** 2)) < sigma
    # a jump the model misses: the gain rises to follow the sensor, then settles again
    jump = np.where(np.arange(n) < n // 2, 0.0, 20 * sigma)
    est, gain = _filtered(jump, lambda e: e, sigma)
    assert gain[n // 2 - 1] < 0.15 and gain[n // 2:n // 2 + 100].max() == pytest.approx(0.5)
    assert abs(np.mean((est - jump)[-500:])) < 0.2 * sigma and gain[-1] < 0.1
    # a model wrong by ten times the noise every sample: nothing to average, the measurement
    walk = np.cumsum(np.random.default_rng(1).normal(0.0, 10 * sigma, n))
    est, gain = _filtered(walk, lambda e: e, sigma)
    noise = np.random.default_rng(0).normal(0.0, sigma, n)  # the draws `_filtered` adds
    assert gain[-1000:].min() == 1.0
    np.testing.assert_allclose(est[-1000:], (walk + noise)[-1000:], atol=1e-9)


def test_pid_anti_windup_recovers_from_saturation():
    limits = Limits(0.0, 10.0)
    pid = PidController(PidConfig(kp=1.0, ki=1000.0), limits, 1000.0)
    pid.reset(measurement=0.0, command=0.0)
    for _ in range(500):  # an unreachable reference saturates the output
        u = pid.step(reference=[100.0], measurement=0.0)
    assert u == 10.0 and pid.internals["saturated"] == 1.0
    assert pid.internals["integral"] < 20.0  # back-calculation held the integral near the limit
    steps = 0
    while pid.step(reference=[0.0], measurement=5.0) >= 10.0:
        steps += 1
    assert steps < 20  # leaves saturation at once when the error reverses


def test_autotuned_pid_tracks_and_beats_its_starting_point():
    make = lambda: make_plant("p753", rate_hz=10_000)  # noqa: E731
    t = np.arange(1, 3001) / 10_000
    ref = 4 * np.sin(2 * np.pi * 20 * t - np.pi / 2) + 4
    report = autotune_pid_iae(make, ref, seed=2, max_evals=40)
    plant = make()
    pid = PidController(report.config, Limits.of(plant.info), 10_000)
    result = closed_loop(plant, pid, ref, seed=3)
    e = ref - result.columns["displacement"][1:]
    rms = float(np.sqrt(np.mean(e[500:] ** 2)))
    start = PidController(PidConfig(kp=0.1 / report.static_gain_um_per_v,
                                    ki=2 * np.pi * 50 / report.static_gain_um_per_v),
                          Limits.of(plant.info), 10_000)
    e0 = ref - closed_loop(plant, start, ref, seed=3).columns["displacement"][1:]
    assert 0.1 < report.static_gain_um_per_v < 0.2  # p753: ~15 um over 120 V
    assert rms < 0.05 and rms < 0.3 * float(np.sqrt(np.mean(e0[500:] ** 2)))


def test_the_tuner_backs_off_an_unstable_start():
    """With 760 g the stage resonates at 1.2 kHz, lightly damped: the tuner's usual start (a
    50 Hz integral loop, kp·gain = 0.1) limit-cycles, and so did every simplex vertex around
    it, rail to rail. Scaled down a decade at a time, the start tracks, and so does the result."""
    make = lambda: make_plant("p753", args={"mechanics.payload_g": 760},  # noqa: E731
                              rate_hz=10_000)
    t = np.arange(1, 5001) / 10_000
    track = 4 * np.sin(2 * np.pi * 10 * t - np.pi / 2) + 4
    settle = settling(make().reset(1).displacement_um, float(track[0]), 0.2, 10_000)
    ref = np.concatenate([settle, track])  # as a trial hands it to the tuner
    report = autotune_pid_iae(make, ref, seed=2, settle_n=settle.size, max_evals=40)
    result = closed_loop(make(), PidController(report.config, Limits.of(make().info), 10_000),
                         ref, seed=3)
    e = (ref - result.columns["displacement"][1:])[settle.size:]
    held = track - track[0]
    assert result.status == "completed"
    assert np.sqrt(np.mean(e ** 2)) < 0.1 * np.sqrt(np.mean(held ** 2))


@pytest.fixture(scope="module")
def ws(tmp_path_factory):
    """runs/id.mcap, dataset id and the NARMAX models/m: built once a session (conftest)."""
    return shared_workspace(tmp_path_factory, "control", P753_NARMAX)


def _trial(ws, controller, *extra, frequency=50, check=True):
    return run_cli("trial", "--plant", "p753", "--controller", controller, "--model", "models/m",
                   "--reference", "sine", "--frequency", frequency, "--amplitude", "4",
                   "--offset", "4", "--duration", "0.2", "--rate", "10000", "--seed", "1",
                   "--out", f"runs/{controller}.mcap", "--force", "--json", *extra,
                   "--workspace", ws, check=check, timeout=300)


def test_nmpc_tracks_a_50hz_sine_better_than_the_tuned_pid(ws):
    pid = json.loads(_trial(ws, "pid").stdout)
    nmpc = json.loads(_trial(ws, "nmpc").stdout)
    assert pid["status"] == nmpc["status"] == "completed"
    assert nmpc["rmse"] < 0.5 * pid["rmse"]  # measured, as the rig reports it
    assert nmpc["metrics_true"]["rmse"] < 0.03
    tuning = pid["controller"]["tuning"]  # the robust tuner searched, and within its margins
    assert tuning["linear_evaluations"] > 10 and tuning["twin_evaluations"] > 5
    assert tuning["margins"]["gain_margin"] >= 2.0 and tuning["margins"]["phase_margin_deg"] >= 40
    log = read_log(ws / "runs" / "nmpc.mcap")
    frame = log.frame()
    assert {"reference", "ctl.iterations", "ctl.damping", "ctl.predicted",
            "ctl.horizon_6"} <= set(frame.columns)
    assert frame["ctl.horizon_0"][-1] == frame["ctl.predicted"][-1]
    assert frame["ctl.iterations"].max() <= 5
    assert log.session["controller"]["config"]["n2"] == 7 and log.end["status"] == "completed"
    metrics = json.loads(run_cli("metrics", "runs/nmpc.mcap", "--json", "--workspace",
                                 ws).stdout)
    assert metrics["rmse"] == pytest.approx(nmpc["rmse"])
    assert set(metrics) >= {"mae", "rmse", "max", "iae", "mean_iae", "rrmse"}


def test_a_diverging_trial_stops_safely_with_a_complete_log(ws):
    # a PID far too weak to follow: the error leaves the --divergence bound
    out = _trial(ws, "pid", "--set", "kp=0.01", "--set", "ki=0", "--divergence", "0.5",
                 check=False)
    assert out.returncode == 3
    summary = json.loads(out.stdout)
    assert summary["status"] == "diverged" and "stayed above" in summary["reason"]
    log = read_log(ws / "runs" / "pid.mcap")
    assert log.complete and log.end["status"] == "diverged"
    command = log.frame()["command"].to_numpy()
    assert command[-1] == 0.0  # brought back to the rest value


def test_nmpc_on_the_model_state_keeps_its_error_under_a_payload(ws):
    """Table V of `001_…`: the model identified unloaded, the stage loaded with 760 g (its
    resonance falls from 5.6 to 1.2 kHz). The measured-state predictor feeds the unmodelled
    ringing back through every lag; the model state sees it only through the filtered d."""
    robust = ["--set", "state=model", "--set", "disturbance_pole=0.9", "--set", "rho=5"]

    def rmse(payload, *extra):
        out = _trial(ws, "nmpc", "--plant-arg", f"mechanics.payload_g={payload}", *extra,
                     frequency=10)
        return json.loads(out.stdout)["rmse"]

    unloaded, loaded = rmse(0, *robust), rmse(760, *robust)
    assert abs(loaded / unloaded - 1) < 0.1 and unloaded < 0.02
    frame = read_log(ws / "runs" / "nmpc.mcap").frame()
    assert frame["ctl.disturbance"].abs().max() > 0  # logged
    # a smaller payload on the measured state: far off, or stopped by the oscillation detector
    measured = json.loads(_trial(ws, "nmpc", "--plant-arg", "mechanics.payload_g=260", "--set",
                                 "state=measured", frequency=10, check=False).stdout)
    assert measured["status"] == "diverged" or measured["rmse"] > 10 * loaded, measured["status"]


def test_the_filtered_state_keeps_the_sensor_noise_out_of_the_loop(ws):
    """With the measured state every sample's noise enters the prediction through the lags and
    the loop copies it onto the stage; the filtered state (the default where the simulator
    declares its 0.5 nm sensor noise) averages it out where the model predicts well."""
    def run(*extra):
        return json.loads(_trial(ws, "nmpc", *extra, frequency=10).stdout)

    measured, filtered = run("--set", "state=measured"), run()
    assert filtered["controller"]["config"]["state"] == "filtered"
    assert filtered["controller"]["config"]["noise_um"] == pytest.approx(0.000517, rel=0.01)
    assert filtered["rmse"] < 0.9 * measured["rmse"]
    gain = read_log(ws / "runs" / "nmpc.mcap").frame()["ctl.filter_gain"].to_numpy()[1:]
    assert 0.05 <= gain.min() and gain.max() <= 0.5 and gain.std() > 0  # it adapts
    quiet = run("--plant-arg", "sensor.noise_nm_rms=0", "--plant-arg", "sensor.lsb_nm=0")
    assert quiet["controller"]["config"]["state"] == "measured"  # nothing to filter
    refused = _trial(ws, "nmpc", "--plant-arg", "sensor.noise_nm_rms=0", "--plant-arg",
                     "sensor.lsb_nm=0", "--set", "state=filtered", check=False)
    assert refused.returncode != 0 and "noise_um" in refused.stderr


def test_a_model_from_another_rate_is_refused(ws):
    out = run_cli("trial", "--plant", "p753", "--rate", "5000", "--controller", "nmpc",
                  "--model", "models/m", "--reference", "sine", "--frequency", "10",
                  "--amplitude", "4", "--offset", "4", "--duration", "0.1", "--out",
                  "runs/x.mcap", "--workspace", ws, check=False)
    assert out.returncode == 2 and "identified at 10000 Hz" in out.stderr
    assert not (ws / "runs" / "x.mcap").exists()


def test_replay_reproduces_a_trial_and_runs_against_the_model_twin(ws):
    direct = json.loads(_trial(ws, "nmpc").stdout)
    pid = json.loads(_trial(ws, "pid").stdout)
    replayed = json.loads(run_cli("replay", "runs/pid.mcap", "--controller", "nmpc", "--model",
                                  "models/m", "--out", "runs/replay.mcap", "--json",
                                  "--workspace", ws, timeout=300).stdout)
    # same reference, same seed, same plant: the replay is the NMPC trial, bit for bit
    assert replayed["rmse"] == direct["rmse"] and replayed["samples"] == direct["samples"]
    log = read_log(ws / "runs" / "replay.mcap")
    assert log.session["replay_of"]["controller"] == "pid"
    # a moderate PI (a 200 Hz integral loop): the IAE-tuned gains sit at the simulator's
    # stability edge, which a twin need not share
    gains = ["--set", "kp=1", "--set", "ki=10000", "--set", "kd=0"]
    on_sim = json.loads(run_cli("replay", "runs/nmpc.mcap", "--controller", "pid", *gains,
                                "--out", "runs/on_sim.mcap", "--json", "--workspace", ws,
                                timeout=300).stdout)
    twin = json.loads(run_cli("replay", "runs/nmpc.mcap", "--controller", "pid", *gains,
                              "--plant", "model:models/m", "--out", "runs/twin.mcap", "--json",
                              "--workspace", ws, timeout=300).stdout)
    assert twin["status"] == "completed" and twin["metrics_true"] is None
    # the twin is the model, not the simulator: close to the simulated PI, not identical
    assert twin["rmse"] != on_sim["rmse"]
    assert on_sim["rmse"] / 2 < twin["rmse"] < 2 * on_sim["rmse"]


def test_compare_lays_out_a_table_iv(ws):
    out = run_cli("compare", "--controllers", "pid,nmpc", "--plant", "p753", "--model",
                  "models/m", "--references", "sine:20", "--duration", "0.1", "--seed", "1",
                  "--markdown", "runs/table.md", "--jobs", "1", "--workspace", ws, timeout=300)
    # --jobs 1: the cells in this process (test_sweeps.py runs them in a pool), not two
    # spawned workers' imports
    table = (ws / "runs" / "table.md").read_text()
    assert "| sine 20 Hz |" in table and "pid/nmpc" in table and table in out.stdout
    assert (ws / "runs" / "compare" / "nmpc_sine20.mcap").exists()
    bad = run_cli("metrics", "runs/id.mcap", "--workspace", ws, check=False)
    assert bad.returncode == 2 and "not a trial log" in bad.stderr
