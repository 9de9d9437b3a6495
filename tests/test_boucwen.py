"""The regenerated Bouc–Wen benchmark: converged integration, the published signal recipe, files
that `workbench import` takes."""

import numpy as np
import polars as pl
import pytest

from workbench import boucwen as B


def _rms(x):
    return float(np.sqrt(np.mean(np.square(x))))


def test_integration_is_converged_and_second_order():
    """Halving the 15 kHz step changes the 750 Hz output by far less than the benchmark's noise,
    and the error falls as h² (Richardson ratio (1 − 1/16)/(1/4 − 1/16) = 5 against h/4)."""
    u = {up: B.multisine(np.random.default_rng(3), periods=1, upsample=up) for up in (20, 40, 80)}
    y = {up: B.integrate(u[up], 1.0 / (750.0 * up))[::up] for up in u}
    e_h, e_h2 = _rms(y[20] - y[80]), _rms(y[40] - y[80])
    assert e_h < 0.05 * B.NOISE_RMS_M  # measured 1.2e-7 m against 8e-6 m of noise
    assert 4.0 < e_h / e_h2 < 6.0


def test_integrator_matches_the_linear_system_when_hysteresis_is_linear():
    """β = 0 makes ż = α ẏ, so z = α y and the system is m ÿ + c ẏ + (k + α) y = u: a sine's
    steady-state amplitude is the linear frequency response's."""
    system = B.BoucWen(beta_per_m=0.0)
    fs, f = 15000.0, 20.0
    t = np.arange(int(4.0 * fs)) / fs
    y = B.integrate(10.0 * np.sin(2 * np.pi * f * t), 1 / fs, system)
    w = 2 * np.pi * f
    gain = 10.0 / abs(system.k_n_per_m + system.alpha_n_per_m - system.m_kg * w**2
                      + 1j * system.c_ns_per_m * w)
    tail = y[t > 3.0]  # transients decay with c/2m = 2.5 /s
    assert abs((tail.max() - tail.min()) / 2 / gain - 1) < 2e-3


def test_multisine_follows_the_benchmark_recipe():
    u = B.multisine(np.random.default_rng(0), periods=2, upsample=1)
    assert u.size == 2 * B.PERIOD and abs(u.std() - 50.0) < 1e-9
    np.testing.assert_allclose(u[:B.PERIOD], u[B.PERIOD:])
    spectrum = np.abs(np.fft.rfft(u[:B.PERIOD]))
    freqs = np.fft.rfftfreq(B.PERIOD, 1 / 750.0)
    excited = freqs[spectrum > 1e-6 * spectrum.max()]
    assert 4.9 < excited.min() < 5.1 and 149.9 < excited.max() < 150.2


def test_noise_is_band_limited_at_the_published_rms():
    n = B.band_limited_noise(np.random.default_rng(1), 150_000, rms=B.NOISE_RMS_M, band_hz=375.0,
                             fs_hz=15000.0)
    assert abs(n.std() - B.NOISE_RMS_M) < 1e-12
    power = np.abs(np.fft.rfft(n)) ** 2
    freqs = np.fft.rfftfreq(n.size, 1 / 15000.0)
    assert power[freqs > 380].sum() < 1e-20 * power.sum()


@pytest.fixture(scope="module")
def short_records():
    return B.generate(7, train_periods=1, sweep_samples=3000)


def test_generate_lengths_noise_and_seed(short_records):
    r = short_records
    assert r.train[0].size == B.PERIOD and r.test_multisine[0].size == B.PERIOD
    assert r.test_sweep[0].size == 3000
    assert 4e-4 < r.train[1].std() < 1e-3  # 0.66 mm RMS at 50 N RMS
    again = B.generate(7, train_periods=1, sweep_samples=3000)
    np.testing.assert_array_equal(again.train[1], r.train[1])
    other = B.generate(8, train_periods=1, sweep_samples=3000)
    assert not np.allclose(other.train[0], r.train[0])


def test_write_then_import(short_records, tmp_path, cli):
    paths = B.write(short_records, tmp_path / "bw")
    frame = pl.read_csv(paths[0])
    assert frame.columns == ["t_s", "force_n", "displacement_um"]
    np.testing.assert_allclose(frame["displacement_um"].to_numpy(), short_records.train[1] * 1e6)
    with pytest.raises(Exception, match="--force"):
        B.write(short_records, tmp_path / "bw")
    cli("import", paths[0], "--out", tmp_path / "t.mcap", "--time", "t_s", "--command",
        "force_n", "--displacement", "displacement_um", cwd=tmp_path)


def test_benchmark_cli_refuses_to_overwrite(tmp_path, cli):
    (tmp_path / "bw").mkdir()
    (tmp_path / "bw" / "train.csv").write_text("x\n")
    proc = cli("benchmark", "boucwen", "--out", "bw", cwd=tmp_path, check=False)
    assert proc.returncode == 2 and "--force" in proc.stderr
    assert (tmp_path / "bw" / "train.csv").read_text() == "x\n"


def test_import_reads_the_benchmarks_own_mat_files(short_records, tmp_path, cli):
    """The benchmark ships each test signal as its own .mat file, one 1×N row variable named
    like the file, without time: `import --with` joins them and `--rate 750` times them."""
    from scipy.io import savemat

    u, y = short_records.test_multisine
    savemat(tmp_path / "uval_multisine.mat", {"uval_multisine": u[None, :]})
    savemat(tmp_path / "yval_multisine.mat", {"yval_multisine": y[None, :]})
    cli("import", "uval_multisine.mat", "--with", "yval_multisine.mat", "--rate", "750",
        "--out", "runs/ms.mcap", "--command", "uval_multisine", "--displacement",
        "yval_multisine", "--unit", "uval_multisine=N", "--unit", "yval_multisine=m",
        cwd=tmp_path, check=True)
    from workbench.logs import read_log

    log = read_log(tmp_path / "runs" / "ms.mcap")
    frame = log.frame()
    np.testing.assert_allclose(frame["displacement"].to_numpy(), y)
    np.testing.assert_allclose(frame["command"].to_numpy(), u)
    assert log.session["units"]["displacement"] == "m"
    assert len(log.session["source"]["also"]) == 1
    proc = cli("import", "uval_multisine.mat", "--with", "uval_multisine.mat", "--rate", "750",
               "--out", "runs/x.mcap", "--command", "uval_multisine", "--displacement",
               "uval_multisine", cwd=tmp_path, check=False)
    assert proc.returncode == 2 and "also in an earlier file" in proc.stderr
