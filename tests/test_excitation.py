import numpy as np
import pytest

from workbench.errors import ConfigError, LimitError
from workbench.excitation import EXCITATIONS, Multisine, Range, make_excitation, prepare

P753 = Range(-20.0, 120.0)
RATE, DURATION = 5000.0, 2.0


def _prepared(kind, **params):
    return prepare(make_excitation(kind, **params), limits=P753, rate_hz=RATE,
                   duration_s=DURATION, seed=3, plant="p753")


@pytest.mark.parametrize("kind", list(EXCITATIONS))
def test_default_signals_fill_but_respect_the_range(kind):
    x = _prepared(kind).render(rate_hz=RATE, duration_s=DURATION, seed=3)
    assert x.shape == (int(RATE * DURATION),)
    assert x.min() >= P753.lo + 0.049 * 140 - 1e-9 and x.max() <= P753.hi - 0.049 * 140 + 1e-9
    assert x.max() - x.min() > 0.3 * 140  # uses the range


@pytest.mark.parametrize("kind", list(EXCITATIONS))
def test_streaming_equals_rendering_and_seeds_reproduce(kind):
    e = _prepared(kind)
    whole = e.render(rate_hz=RATE, duration_s=DURATION, seed=3)
    src = e.source(rate_hz=RATE, duration_s=DURATION, seed=3)
    parts = []
    while len(parts) == 0 or sum(map(len, parts)) < src.total:
        parts.append(src.take(333))
    assert np.array_equal(np.concatenate(parts), whole)
    assert np.array_equal(e.render(rate_hz=RATE, duration_s=DURATION, seed=3), whole)


def test_random_signals_depend_on_the_seed():
    for kind in ("multisine", "aprbs", "mixed-sines"):
        e = _prepared(kind)
        a = e.render(rate_hz=RATE, duration_s=DURATION, seed=1)
        b = e.render(rate_hz=RATE, duration_s=DURATION, seed=2)
        assert not np.array_equal(a, b), kind


def test_multisine_power_lies_in_its_band_and_rms_is_honoured():
    e = _prepared("multisine", band_hz=(10.0, 50.0), rms=10.0, periods=2)
    x = e.render(rate_hz=RATE, duration_s=DURATION, seed=3)
    assert np.std(x) == pytest.approx(10.0, rel=1e-9)
    spectrum = np.abs(np.fft.rfft(x - x.mean())) ** 2
    f = np.fft.rfftfreq(x.size, 1 / RATE)
    inside = spectrum[(f >= 10) & (f <= 50)].sum()
    assert inside / spectrum.sum() > 1 - 1e-9
    half = x.size // 2
    assert np.allclose(x[:half], x[half:])  # two identical periods


def test_sine_starts_at_its_minimum_like_the_tie_hysteresis_test():
    e = _prepared("sine", amplitude=40.0, offset=50.0, frequency_hz=1.0)
    x = e.render(rate_hz=RATE, duration_s=DURATION, seed=0)
    assert x[0] == pytest.approx(10.0)
    assert x.max() == pytest.approx(90.0, abs=1e-3)


def test_out_of_range_is_refused_with_the_amount():
    with pytest.raises(LimitError, match=r"130 V, 10 V above p753's limit of 120 V"):
        _prepared("sine", amplitude=80.0, offset=50.0)
    with pytest.raises(LimitError, match="below"):
        _prepared("triangle", amplitude=30.0, offset=0.0)
    with pytest.raises(LimitError, match="--rms"):
        _prepared("multisine", rms=60.0)


def test_bad_parameters_are_refused():
    with pytest.raises(ConfigError, match="Nyquist"):
        _prepared("sine", frequency_hz=3000.0)
    with pytest.raises(ConfigError, match="does not take"):
        make_excitation("sine", band_hz=(1, 2))
    with pytest.raises(ConfigError, match="no frequency line"):
        _prepared("multisine", band_hz=(0.1, 0.2))
    with pytest.raises(ConfigError, match="unknown excitation"):
        make_excitation("noise")


def test_multisine_periods_stay_bounded_for_long_runs():
    lines_period, _ = Multisine(band_hz=(1.0, 10.0))._lines(10_000.0, 3600.0)
    assert lines_period <= 60 * 10_000


@pytest.mark.parametrize("kind", ["multisine", "sine", "aprbs", "step"])
def test_a_dither_adds_bounded_alternation_inside_the_range_and_streams_like_the_whole(kind):
    from workbench.excitation import Dithered

    e = prepare(Dithered(base=make_excitation(kind), dither=2.0), limits=P753, rate_hz=RATE,
                duration_s=DURATION, seed=3, plant="p753")
    x = e.render(rate_hz=RATE, duration_s=DURATION, seed=3)
    lo, hi = e.bounds()
    margin = 0.05 * (140 - 2 * 2.0)  # a default amplitude gives up the dither's room
    assert lo == pytest.approx(P753.lo + margin) and hi == pytest.approx(P753.hi - margin)
    assert lo <= x.min() and x.max() <= hi
    base = e.base.render(rate_hz=RATE, duration_s=DURATION, seed=3)
    d = x - base
    assert np.abs(d).max() <= 2.0 and np.std(d) == pytest.approx(2.0 / np.sqrt(3), rel=0.05)
    assert np.mean(d[1:] * d[:-1] < 0) == pytest.approx(0.5, abs=0.05)  # sign flips each period
    src = e.source(rate_hz=RATE, duration_s=DURATION, seed=3)
    parts = [src.take(777) for _ in range(-(-src.total // 777))]
    assert np.array_equal(np.concatenate(parts), x)
    assert e.describe()["dither"] == 2.0 and e.describe()["kind"] == kind


def test_a_dither_that_does_not_fit_is_refused_naming_it():
    from workbench.excitation import Dithered

    with pytest.raises(ConfigError, match="--dither"):
        prepare(Dithered(base=make_excitation("sine", frequency_hz=1.0), dither=80.0),
                limits=P753, rate_hz=RATE, duration_s=DURATION, seed=3, plant="p753")
    with pytest.raises(LimitError, match="dithered excitation reaches"):
        prepare(Dithered(base=make_excitation("sine", frequency_hz=1.0, amplitude=69.0,
                                              offset=50.0), dither=2.0),
                limits=P753, rate_hz=RATE, duration_s=DURATION, seed=3, plant="p753")
    with pytest.raises(LimitError, match="--dither 2 V"):
        prepare(Dithered(base=make_excitation("multisine", rms=30.0), dither=2.0),
                limits=P753, rate_hz=RATE, duration_s=DURATION, seed=3, plant="p753")


def test_acquire_takes_a_dither_and_logs_it(tmp_path):
    from conftest import run_main

    from workbench.excitation import Dithered
    from workbench.logs import read_log

    run_main("acquire", "--plant", "p753", "--excitation", "sine", "--frequency", "5",
             "--duration", "0.2", "--dither", "1.5", "--settle", "0", "--seed", "4", "--out",
             "runs/d.mcap", "--workspace", tmp_path)
    log = read_log(tmp_path / "runs" / "d.mcap")
    assert log.session["excitation"]["dither"] == 1.5
    u = log.frame()["command"].to_numpy()[1:]  # the rest row first
    e = prepare(Dithered(base=make_excitation("sine", frequency_hz=5.0), dither=1.5),
                limits=P753, rate_hz=10000.0, duration_s=0.2, seed=4, plant="p753")
    assert np.array_equal(u, e.render(rate_hz=10000.0, duration_s=0.2, seed=4))
    assert np.std(u - e.base.render(rate_hz=10000.0, duration_s=0.2, seed=4)) == \
        pytest.approx(1.5 / np.sqrt(3), rel=0.05)
