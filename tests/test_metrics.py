"""The figures of merit against closed forms: every table in the README is computed by these
functions, so a factor lost here would move all of them together (and keep every ratio)."""

import numpy as np
import pytest

from workbench.metrics import TrackingAccumulator, errors, hysteresis_loop, tracking


def test_tracking_errors_of_a_sine_error_are_its_closed_forms():
    rate, f, a = 10_000.0, 10.0, 0.003  # ten whole periods of e = a·sin(2πft), in um
    t = np.arange(10_000) / rate
    r = 4.0 * np.sin(2 * np.pi * 1.0 * t - np.pi / 2) + 4.0
    e = a * np.sin(2 * np.pi * f * t)
    m = tracking(r, r - e, rate)
    assert m["rmse"] == pytest.approx(a / np.sqrt(2), rel=1e-9)
    assert m["mae"] == pytest.approx(2 * a / np.pi, rel=1e-5)  # sampled: 3e-6 off the integral
    assert m["max"] == pytest.approx(a, rel=1e-6)
    assert m["iae"] == pytest.approx(2 * a / np.pi * 1.0, rel=1e-5)  # Σ|e|·Δt over 1 s
    assert m["mean_iae"] == pytest.approx(m["iae"] / 10_000)
    # RRMSE = 100·sqrt(Σe²/Σr²): r = 4 − 4cos over whole periods has mean square 24
    assert m["rrmse"] == pytest.approx(100 * (a / np.sqrt(2)) / np.sqrt(24.0), rel=1e-6)
    assert m["samples"] == 10_000


def test_final_error_is_the_signed_mean_of_the_last_50_ms():
    rate = 1000.0
    r = np.full(1000, 30.0)
    y = np.concatenate([np.zeros(950), np.full(50, 29.9)])  # the last 50 samples 0.1 short
    assert tracking(r, y, rate)["final_error"] == pytest.approx(0.1)
    assert tracking(r, np.full(1000, 30.2), rate)["final_error"] == pytest.approx(-0.2)


def test_identification_errors_nrmse_over_the_range_and_fit():
    y = np.sin(np.linspace(0, 20 * np.pi, 20_001))  # range 2, ‖y − ȳ‖ = sqrt(n/2)
    e = 0.01 * np.cos(np.linspace(0, 20 * np.pi, 20_001))
    m = errors(y + e, y)
    assert m["rmse"] == pytest.approx(0.01 / np.sqrt(2), rel=1e-3)
    assert m["nrmse"] == pytest.approx(m["rmse"] / 2.0, rel=1e-9)
    assert m["fit_percent"] == pytest.approx(100 * (1 - 0.01), rel=1e-4)
    assert errors(np.full_like(y, y.mean()), y)["fit_percent"] == pytest.approx(0.0, abs=1e-9)


def test_the_accumulator_equals_the_batch_figures_over_any_blocks():
    rng = np.random.default_rng(3)
    r, y = rng.normal(5, 2, 10_001), rng.normal(5, 2, 10_001)
    acc = TrackingAccumulator(10_000.0)
    for lo in range(0, r.size, 777):
        acc.add(r[lo:lo + 777], y[lo:lo + 777])
    batch, streamed = tracking(r, y, 10_000.0), acc.result()
    for key in ("rmse", "mae", "max", "iae", "rrmse", "final_error", "samples"):
        assert streamed[key] == pytest.approx(batch[key], rel=1e-9), key


def test_hysteresis_loop_width_of_a_phase_lagged_ellipse():
    """y = sin(θ − φ) against u = sin θ: the branches differ by 2 sin φ at u = 0 over a
    peak-to-peak output of 2, so the width is sin φ."""
    theta = np.linspace(0, 2 * np.pi, 40_001)
    phi = 0.2
    travel, width = hysteresis_loop(np.sin(theta), np.sin(theta - phi))
    assert travel == pytest.approx(2.0, rel=1e-6)
    assert width == pytest.approx(np.sin(phi), rel=1e-3)
