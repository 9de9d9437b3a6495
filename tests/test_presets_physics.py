"""The physics of every preset, measured the way one would on the bench."""

import numpy as np
import pytest

from workbench.excitation import Range, make_excitation, prepare
from workbench.metrics import hysteresis_loop as loop_width
from workbench.composition import make_plant
from workbench.plants import PRESETS

TARGETS = {  # preset: (travel of a 1 Hz full-range sine [um], loop width [fraction])
    "p753": (15.0, 0.12), "pk4fyc2": (38.5, 0.14), "selfsensing250": (12.0, 0.12),
    "passd": (12.0, 0.12),
}


def full_range_sine(name: str, rate_hz: float = 2000.0, periods: int = 3):
    plant = make_plant(name, rate_hz=rate_hz)
    info = plant.info
    a = (info.command_max_v - info.command_min_v) / 2
    t = np.arange(int(periods * rate_hz)) / rate_hz
    u = info.command_min_v + a + a * np.sin(2 * np.pi * t - np.pi / 2)
    plant.reset(0)
    return plant.simulate(u), int(rate_hz)


@pytest.mark.parametrize("name", list(PRESETS))
def test_hysteresis_loop_of_a_1hz_full_range_sine(name):
    block, n = full_range_sine(name)
    travel, width = loop_width(block["piezo_voltage"][-n:], block["true_displacement"][-n:])
    target_travel, target_width = TARGETS[name]
    assert travel == pytest.approx(target_travel, rel=0.03)
    assert width == pytest.approx(target_width, abs=0.01)
    sensor = PRESETS[name].params
    sensor = (sensor.pea if name == "passd" else sensor).sensor
    if sensor.rate_hz == 0 and sensor.delay_periods == 0:
        # the commanded loop, as a user sees it through the sensor, is as wide
        _, seen = loop_width(block["command"][-n:], block["displacement"][-n:])
        assert seen == pytest.approx(target_width, abs=0.01)


def test_hysteresis_is_rate_independent_at_low_frequency():
    plant = make_plant("p753", rate_hz=2000.0)
    widths = []
    for f in (0.2, 2.0):
        t = np.arange(int(3 / f * 2000)) / 2000
        plant.reset(0)
        b = plant.simulate(50 + 70 * np.sin(2 * np.pi * f * t - np.pi / 2))
        last = int(2000 / f)
        widths.append(loop_width(b["piezo_voltage"][-last:], b["true_displacement"][-last:])[1])
    assert widths[0] == pytest.approx(widths[1], abs=0.01)


@pytest.mark.parametrize("name", list(PRESETS))
def test_creep_after_a_step_follows_the_log_law(name):
    plant = make_plant(name, rate_hz=1000.0)
    info = plant.info
    rest = plant.reset(0).states["true_displacement"]
    level = info.command_min_v + 0.8 * (info.command_max_v - info.command_min_v)
    step = plant.simulate(np.full(20_000, level))["true_displacement"] - rest
    at = {s: step[int(s * 1000) - 1] for s in (0.2, 2.0, 20.0)}
    params = PRESETS[name].params
    expected = (params.pea if name == "passd" else params).creep.per_decade
    for early, late in ((0.2, 2.0), (2.0, 20.0)):
        rise = at[late] / at[early] - 1  # growth over one decade of time
        assert 0.008 <= rise <= 0.02
        assert rise == pytest.approx(expected, rel=0.25)


def lock_in(plant, f: float, rate: float, amplitude: float, offset: float,
            out: str = "true_displacement", inp: str = "piezo_voltage") -> complex:
    n = int(max(0.04, 40 / f) * rate)
    t = np.arange(n) / rate
    plant.reset(0)
    b = plant.simulate(offset + amplitude * np.sin(2 * np.pi * f * t))
    keep = slice(n // 2, n)
    ref = np.exp(-2j * np.pi * f * t[keep])
    return (np.mean(b[out][keep] * ref)) / (np.mean(b[inp][keep] * ref))


def test_p753_resonance_peak_and_its_payload_shift():
    freqs = np.linspace(3000, 8000, 41)
    plant = make_plant("p753", rate_hz=40_000.0)
    mag = [abs(lock_in(plant, f, 40_000.0, 1.0, 50.0)) for f in freqs]
    assert freqs[int(np.argmax(mag))] == pytest.approx(5600, rel=0.03)
    assert max(mag) > 3 * mag[0]
    loaded = make_plant("p753", rate_hz=40_000.0, args={"payload_g": 260})
    freqs = np.linspace(1000, 4000, 41)
    mag = [abs(lock_in(loaded, f, 40_000.0, 1.0, 50.0)) for f in freqs]
    m0 = 45.0e6 / (2 * np.pi * 5600) ** 2
    expected = 5600 * np.sqrt(m0 / (m0 + 0.26))
    assert freqs[int(np.argmax(mag))] == pytest.approx(expected, rel=0.04)


def test_p753_small_signal_bandwidth_is_the_tie_papers():
    """command -> measured displacement is -3 dB near 1.5 kHz, like 001_…'s G(z) poles."""
    plant = make_plant("p753", rate_hz=40_000.0)
    low = abs(lock_in(plant, 20.0, 40_000.0, 2.0, 50.0, out="displacement", inp="command"))
    freqs = np.linspace(800, 2500, 18)
    gains = [abs(lock_in(plant, f, 40_000.0, 2.0, 50.0, out="displacement", inp="command")) / low
             for f in freqs]
    f3db = np.interp(-1 / np.sqrt(2), -np.array(gains), freqs)
    assert f3db == pytest.approx(1500, rel=0.15)


def test_hysteresis_does_not_depend_on_the_control_rate():
    widths = []
    for rate in (1000.0, 20_000.0):
        plant = make_plant("p753", rate_hz=rate)
        t = np.arange(3 * int(rate)) / rate
        b = plant.simulate(50 + 70 * np.sin(2 * np.pi * t - np.pi / 2))
        widths.append(loop_width(b["command"][-int(rate):], b["displacement"][-int(rate):]))
    assert widths[0][0] == pytest.approx(widths[1][0], rel=0.005)
    assert widths[0][1] == pytest.approx(widths[1][1], abs=0.002)


def test_pk4fyc2_is_limited_by_its_1khz_driver():
    plant = make_plant("pk4fyc2", rate_hz=20_000.0)
    g = {f: abs(lock_in(plant, f, 20_000.0, 2.0, 75.0, inp="command")) for f in (10, 1000, 3000)}
    assert g[1000] / g[10] == pytest.approx(1 / np.sqrt(2), rel=0.1)
    assert g[3000] < g[1000]  # no resonance below the 34 kHz stack mode


def test_selfsensing250_feedback_is_one_period_late_sometimes_two():
    plant = make_plant("selfsensing250", args={"noise_nm_rms": 0.0, "lsb_nm": 0.0})
    assert plant.info.rate_hz == 250.0
    plant.reset(5)
    t = np.arange(5000) / 250.0
    b = plant.simulate(30 + 25 * np.sin(2 * np.pi * 0.7 * t))
    y, x = b["displacement"][10:], b["true_displacement"]
    lags = np.argmin([np.abs(y - x[10 - lag:len(x) - lag]) for lag in range(4)], axis=0)
    share = np.bincount(lags, minlength=4) / lags.size
    assert share[0] < 0.002 and share[3] < 0.002  # ties at the sine's turning points
    assert share[1] > 0.75
    assert share[2] == pytest.approx(0.15, abs=0.04)


def test_sensor_noise_and_quantisation():
    plant = make_plant("p753")
    plant.reset(1)
    b = plant.simulate(np.full(20_000, 40.0))
    err = (b["displacement"] - b["true_displacement"])[5000:]
    assert np.std(err) * 1e3 == pytest.approx(np.hypot(0.5, 0.46 / np.sqrt(12)), rel=0.1)
    lsb = 0.46e-3
    assert np.allclose(b["displacement"] / lsb, np.round(b["displacement"] / lsb))


def test_passd_sawtooth_advances_the_end_effector_beyond_the_stroke():
    plant = make_plant("passd")
    info = plant.info
    e = prepare(make_excitation("sawtooth", frequency_hz=5.0),
                limits=Range(info.command_min_v, info.command_max_v), rate_hz=1000.0,
                duration_s=2.0, seed=0, plant="passd")
    plant.reset(0)
    b = plant.simulate(e.render(rate_hz=1000.0, duration_s=2.0))
    y = b["true_end_effector"]
    per_period = np.diff(y[199::200])
    assert np.all((per_period > 8.0) & (per_period < 11.0))
    assert y[-1] > 80.0 and np.ptp(b["true_displacement"]) < 13.0
    seen = np.abs(b["end_effector"] - y)
    assert np.median(seen) < 0.008 and seen.max() < 0.1  # 10 nm inductive sensor


def test_passd_slow_motion_sticks():
    plant = make_plant("passd")
    plant.reset(0)
    t = np.arange(2000) / 1000.0
    b = plant.simulate(100 * (1 - np.cos(2 * np.pi * 0.5 * t)) / 2)  # 0 -> 100 V -> 0
    slip = b["true_end_effector"] - b["true_displacement"]
    assert np.ptp(slip - slip[0]) < 0.05  # follows the stack within 50 nm


@pytest.mark.parametrize("name", list(PRESETS))
def test_determinism_per_seed(name):
    plant = make_plant(name)
    u = np.linspace(plant.info.command_min_v, plant.info.command_max_v, 500)
    runs = []
    for seed in (1, 1, 2):
        plant.reset(seed)
        runs.append(plant.simulate(u))
    assert all(np.array_equal(runs[0][k], runs[1][k]) for k in runs[0])
    assert not np.array_equal(runs[0]["displacement"], runs[2]["displacement"])
    assert np.array_equal(runs[0]["true_displacement"], runs[2]["true_displacement"])
