"""Robust tuning: the PID's margins on a linearised twin, the ensemble, the envelope detector,
the device check, relay autotuning; readings with latency (declared, identified, aimed at,
scored)."""

import math
import sys

import numpy as np
import pytest
from conftest import ROOT, run_cli

from workbench.composition import make_plant
from workbench.control.aim import StageAim
from workbench.control.base import Limits
from workbench.control.pid import PidConfig, PidController
from workbench.errors import ConfigError
from workbench.loop import Divergence, closed_loop
from workbench.metrics import ReadingInstants, reference_at_readings
from workbench.models.delay import input_delay
from workbench.tuning.ensemble import (EnsembleSpec, Member, build_members, member_iae,
                                       perturbed_twins)
from workbench.tuning.linear import LinearModel
from workbench.tuning.margins import margins, pid_polynomials
from workbench.tuning.pid import autotune_pid, autotune_pid_iae
from workbench.tuning.relay import relay_pid
from workbench.tuning.verify import verify_pid

STAGES = str(ROOT / "tests" / "stages")


sys.path.insert(0, STAGES)
from lagged_stage import LaggedStage as Lagged  # noqa: E402  (a plugin of tests/stages)


def _sine(n=1500, rate=1000.0, f=2.0, amp=3.0, offset=8.0):
    t = np.arange(1, n + 1) / rate
    return offset + amp * np.sin(2 * np.pi * f * t - np.pi / 2)


def test_margins_of_an_integral_loop_match_the_analysis():
    """I-only PID on y(k) = g u(k): L = K q⁻²/(1 − q⁻¹), K = g·ki·Ts; z² − z + K = 0 is stable
    iff K < 1, so GM = 1/K; |L| = 1 at ω_c = 2 asin(K/2), where PM = 90° − 1.5 ω_c."""
    g, rate, K = 0.25, 1000.0, 0.3
    nc, dc = pid_polynomials(0.0, K / (g / rate), 0.0, 10.0, rate)
    m = margins(np.array([1.0]), np.array([g]), nc, dc, rate)
    wc = 2 * math.asin(K / 2)
    assert m.gain == pytest.approx(1 / K, rel=1e-3)
    assert m.phase_deg == pytest.approx(90 - math.degrees(1.5 * wc), abs=0.05)
    assert m.crossover_hz == pytest.approx(wc * rate / (2 * math.pi), rel=1e-3)
    assert m.pole_radius == pytest.approx(math.sqrt(K), rel=1e-9) and m.stable
    nc, dc = pid_polynomials(0.0, 1.05 / (g / rate), 0.0, 10.0, rate)
    assert not margins(np.array([1.0]), np.array([g]), nc, dc, rate).stable  # K > 1


def test_the_linear_members_simulate_the_pid_of_the_trials():
    """`member_iae` runs `PidController`'s algorithm: the same IAE as the controller in the
    real loop on a plant that is exactly the member (a linear, noise-free lag)."""
    plant = Lagged(gain=0.2, delay=1, pole=0.3, noise_um=0.0)
    member = Member("lag", np.array([1.0, -0.3]), np.array([0.0, 0.7 * 0.2]))
    gains = np.array([0.8, 300.0, 1e-4])
    ref = _sine() - _sine()[0]  # from the rest position, 0: the member's deviation variables
    pid = PidController(PidConfig(kp=0.8, ki=300.0, kd=1e-4), Limits(-1e9, 1e9), 1000.0)
    y = closed_loop(plant, pid, ref, seed=0).columns["displacement"][1:]
    iae_loop = float(np.sum(np.abs(ref[200:] - y[200:])) / 1000.0)
    assert member_iae(gains, member, ref, 200, 1000.0, seed=0) == pytest.approx(iae_loop,
                                                                                 rel=1e-9)


def test_robust_gains_hold_where_the_nominal_tuner_shakes_the_stage():
    """The twin says gain 0.2 and one period of delay; the stage has 0.3 (×1.5) and two
    periods. The IAE tuner's gains, at the edge of the twin's stability, shake the stage (a
    limit cycle the command range bounds, or a divergence); the robust tuner's, stable on
    every member, track it."""
    ref = _sine()
    twin = lambda: Lagged(gain=0.2, delay=1)  # noqa: E731
    stage = Lagged(gain=0.3, delay=2)
    robust = autotune_pid(twin, ref, seed=1, settle_n=0, derivative=False, noise_um=0.002)
    nominal = autotune_pid_iae(twin, ref, seed=1, derivative=False, max_evals=60)
    runs = {}
    for name, report in (("robust", robust), ("nominal", nominal)):
        pid = PidController(report.config, Limits.of(stage.info), 1000.0)
        run = closed_loop(stage, pid, ref, seed=2, divergence=Divergence.for_reference(
            ref, 1000.0).with_envelope(rate_hz=1000.0, floor_um=0.7))
        e = (ref[:run.columns["t_ns"].size - 1] - run.columns["displacement"][1:])[300:]
        runs[name] = (run.status, float(np.sqrt(np.mean(e ** 2))) if e.size else np.inf)
    assert runs["robust"][0] == "completed" and runs["robust"][1] < 0.1
    assert runs["nominal"][0] == "diverged" or runs["nominal"][1] > 1.0
    m = robust.robust["margins"]
    assert m["gain_margin"] >= 2.0 and m["phase_margin_deg"] >= 40.0
    assert all(v["pole_radius"] < 1 and v["modulus_margin"] >= 1 / 3 - 1e-6
               for v in robust.robust["members"].values())


def test_a_twin_no_gains_can_hold_is_refused_not_tuned_to_its_best_try():
    twin = lambda: Lagged(gain=-0.2, delay=1)  # noqa: E731 — a sign no PID here can hold
    with pytest.raises(ConfigError, match="no PID gains meet the margins"):
        autotune_pid(twin, _sine(), seed=1, derivative=False)


def test_a_trial_whose_tuner_finds_no_gains_exits_2(tmp_path):
    out = run_cli("trial", "--plant", "py:lagged_stage:LaggedStage", "--plant-arg", "gain=-0.2",
                  "--controller", "pid", "--reference", "sine", "--frequency", "2",
                  "--amplitude", "2", "--offset", "-6", "--duration", "0.5", "--out",
                  "runs/t.mcap", "--workspace", tmp_path, cwd=STAGES, check=False)
    assert out.returncode == 2
    assert out.stderr.count("\n") == 1 and "no PID gains meet the margins" in out.stderr
    assert not (tmp_path / "runs" / "t.mcap").exists()


def test_the_envelope_detector_stops_a_limit_cycle_the_span_bound_never_sees():
    """Gains twice too high for two periods of delay: a rail-to-rail limit cycle that crosses
    the span bound a sample or two at a time, so the span detector lets it run (6 µm RMS for 3
    s); the envelope detector stops it within a tenth of a second. A weak loop with a large,
    smooth error is left alone."""
    stage = Lagged(gain=0.2, delay=2)
    ref = _sine(n=3000)
    span = Divergence.for_reference(ref, 1000.0)
    both = span.with_envelope(rate_hz=1000.0, floor_um=0.7)
    shaky = PidConfig(kp=6.0, ki=4000.0)
    late = closed_loop(stage, PidController(shaky, Limits.of(stage.info), 1000.0), ref, seed=0,
                       divergence=span)
    y = late.columns["displacement"][1:]
    assert late.status == "completed" and np.sqrt(np.mean((ref - y)[300:] ** 2)) > 3.0
    early = closed_loop(stage, PidController(shaky, Limits.of(stage.info), 1000.0), ref, seed=0,
                        divergence=both)
    assert early.status == "diverged" and "oscillates" in early.reason
    assert early.columns["t_ns"].size < 150
    for weak in (PidConfig(kp=0.05, ki=20.0), PidConfig(kp=0.2, ki=200.0)):
        calm = PidController(weak, Limits.of(stage.info), 1000.0)
        assert closed_loop(stage, calm, ref, seed=0, divergence=both).status == "completed"


def test_the_device_check_backs_off_gains_that_oscillate():
    stage = Lagged(gain=0.2, delay=2)
    shaky = PidConfig(kp=6.0, ki=4000.0)  # a limit cycle on this stage (the test above)
    config, check = verify_pid(stage, shaky, _sine(), seed=0)
    assert check["passed"] and check["attempts"][0]["status"] == "diverged"
    assert config.kp < shaky.kp and len(check["attempts"]) >= 2
    with pytest.raises(ConfigError, match="oscillated"):
        verify_pid(stage, PidConfig(kp=40.0, ki=40000.0), _sine(), seed=0)


def test_relay_autotuning_finds_the_ultimate_point_and_a_stable_pi():
    """On y(k) = g u(k − 1)-like stages the relay cycles at Nyquist (period 2 T for one period
    of loop delay, 4–6 T with two): the Tyreus–Luyben PI from it tracks."""
    for delay in (0, 1):
        stage = Lagged(gain=0.2, delay=delay, pole=0.0)
        config, report = relay_pid(stage, _sine(), seed=0)
        assert 1.8e-3 <= report["ultimate_period_s"] <= 6.5e-3
        pid = PidController(config, Limits.of(stage.info), 1000.0)
        run = closed_loop(stage, pid, _sine(), seed=1,
                          divergence=Divergence.for_reference(_sine(), 1000.0))
        assert run.status == "completed"


def test_stage_aim_and_the_metrics_agree_on_the_instants():
    rng = np.random.default_rng(0)
    r = rng.normal(size=400)
    for L in (0.0, 0.16, 1.0, 1.19, 2.5):
        aim = StageAim(L)
        aim.reset(r[0])
        stepped = np.array([aim.shift(r[k:k + 3])[0] for k in range(r.size)])
        np.testing.assert_allclose(stepped, reference_at_readings(r, L), atol=1e-12)
        if 0 < L < 1:  # the whole preview, bit for bit the general formula (its fast path)
            aim.reset(r[0])
            past = r[0]
            for k in range(20):
                ext = np.concatenate([[past], r[k:k + 7]])
                expected = (1.0 - L) * ext[1:] + L * ext[:-1]
                assert np.array_equal(aim.shift(r[k:k + 7]), expected)
                past = r[k]
        blocks = ReadingInstants(L)
        streamed = np.concatenate([blocks(r[i:i + 37]) for i in range(0, r.size, 37)])
        np.testing.assert_allclose(streamed, reference_at_readings(r, L), atol=1e-12)


def test_a_late_reading_is_scored_against_the_reference_it_measured():
    """A stage that follows r exactly, read two periods late, scores 0 once aligned."""
    r = _sine()
    late = np.concatenate([[r[0], r[0]], r[:-2]])
    assert np.max(np.abs(reference_at_readings(r, 2.0) - late)) < 1e-12


def test_preset_latencies_are_what_their_sensors_measure():
    """The declared latency is the delay between the true and the measured displacement on a
    slow sine (their phase difference over ω), within 5 % (selfsensing250's includes the 15 %
    of samples a period later still)."""
    for name, rate in (("p753", 10_000.0), ("selfsensing250", 250.0), ("pk4fyc2", 1000.0)):
        plant = make_plant(name, args={"sensor.noise_nm_rms": 0.0})
        plant.reset(3)
        n = round(4 * rate)
        f = 5.0 if rate > 1000 else 1.0
        t = np.arange(1, n + 1) / rate
        block = plant.simulate(30 + 20 * np.sin(2 * np.pi * f * t))
        lag = []
        for key in ("true_displacement", "displacement"):
            y = block[key][n // 4:] - np.mean(block[key][n // 4:])
            z = np.exp(-2j * np.pi * f * t[n // 4:])
            lag.append(np.angle(np.sum(y * z)))
        delay = (lag[0] - lag[1]) / (2 * np.pi * f)
        assert delay == pytest.approx(plant.info.latency_s, rel=0.05, abs=2e-6), name


def test_input_delay_is_read_from_a_record_where_it_shows():
    rng = np.random.default_rng(1)
    for delay, want in ((0, 0), (1, 1), (2, 2)):
        stage = Lagged(gain=0.2, delay=delay, pole=0.5, noise_um=0.001)
        stage.reset(0)
        u = np.repeat(rng.uniform(10, 90, 500), 4)
        y = stage.simulate(u)["displacement"]
        assert input_delay([(u, y)])[0] == want


def test_members_span_gain_delay_and_a_declared_resonance():
    model = LinearModel(np.array([1.0, -0.5]), np.array([0.1]), 1000.0, 0.001, 50.0, 10.0)
    members, notes = build_members(model, EnsembleSpec(), noise_um=0.001,
                                   resonance=(1800.0, 0.05))
    names = [m.name for m in members]
    assert names[:5] == ["nominal", "gain ×0.5", "gain ×1.5", "+1 period of delay",
                         "+2 periods of delay"] and names[5].startswith("resonance 1260 Hz")
    dc = [float(np.sum(m.b) / np.sum(m.a)) for m in members]
    assert dc == pytest.approx([0.2, 0.1, 0.3, 0.2, 0.2, 0.2])  # the shift keeps the DC gain
    assert not notes
    _, notes = build_members(model, EnsembleSpec(), noise_um=0.0, resonance=None)
    assert notes == ["the plant declares no resonance: not shifted"]


def test_the_ensemble_as_nonlinear_twins_for_other_tuners():
    """`perturbed_twins` (for the IFTSMC's tuner): the reading scaled around rest, delayed,
    or filtered through the resonance shift, which keeps the DC gain."""
    twins = dict(perturbed_twins(lambda: Lagged(gain=0.2, delay=0, pole=0.5, noise_um=0.0),
                                 resonance=(300.0, 0.05)))
    u = np.full(400, 50.0)
    ys = {}
    for name, make in twins.items():
        plant = make()
        plant.reset(0)
        ys[name] = plant.simulate(u)["displacement"]
    nominal = ys["nominal"]
    np.testing.assert_allclose(ys["gain ×1.5"], 1.5 * nominal, atol=1e-12)
    np.testing.assert_allclose(ys["+2 delay"][2:], nominal[:-2], atol=1e-12)
    assert ys["resonance"][-1] == pytest.approx(nominal[-1], rel=1e-6)
    assert np.max(np.abs(ys["resonance"] - nominal)) > 0.05  # it rings where the stage did not
