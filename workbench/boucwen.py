"""The Bouc–Wen hysteretic benchmark (Noël & Schoukens, 2016), regenerated from its equations.

System (the benchmark's eq. 1–2), force u [N] in, displacement y [m] out::

    m_L ÿ + c_L ẏ + k_L y + z = u
    ż = α ẏ − β (γ |ẏ| |z|^(ν−1) z + δ ẏ |z|^ν)

with m_L = 2 kg, c_L = 10 N s/m, k_L = 5·10⁴ N/m, α = 5·10⁴ N/m, β = 10³ m⁻¹, γ = 0.8,
δ = −1.1, ν = 1, started at rest. The benchmark's recipe (its ``BoucWen_ExampleIntegration.m``):
signals are built at the integration rate 15 kHz (upsampling 20 over the working 750 Hz), the
system is integrated by Newmark's method, the output is low-pass filtered and decimated by the
prime factors 2, 2, 5 with order-30 FIR filters (MATLAB ``decimate(…, 'fir')``) and the input is
downsampled; an extra period is simulated and dropped against the filters' edge effects. The
training input is a random-phase multisine, 5–150 Hz, RMS 50 N, 8192 samples per period at
750 Hz, 5 periods (40 960 samples); the integrator adds Gaussian output noise band-limited to
0–375 Hz with RMS 8·10⁻³ mm at 15 kHz (about 7.4 µm after decimation).

The benchmark's own integrator ships obfuscated (``.p``); `integrate` is our Newmark average-
acceleration scheme (β_N = 1/4, γ_N = 1/2) with the hysteretic state advanced by the trapezoidal
rule, both implicit and solved together by Newton's method at every step; `tests/test_boucwen.py`
shows it converged at 15 kHz (halving the step changes the output by far less than the noise).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from workbench.errors import ConfigError

FS_HZ = 750.0  # working sampling frequency
UPSAMPLE = 20  # integration at 15 kHz
PERIOD = 8192  # samples per multisine period at 750 Hz
NOISE_RMS_M = 8e-6  # 8e-3 mm, band-limited to 0-375 Hz, added at the integration rate
NOISE_BAND_HZ = 375.0


@dataclass(frozen=True)
class BoucWen:
    """The benchmark's parameters (SI units)."""

    m_kg: float = 2.0
    c_ns_per_m: float = 10.0
    k_n_per_m: float = 5e4
    alpha_n_per_m: float = 5e4
    beta_per_m: float = 1e3
    gamma: float = 0.8
    delta: float = -1.1
    nu: float = 1.0


@numba.njit(cache=True)
def _g(v, z, p):
    """ż(v, z) and its partial derivatives in v and z (eq. 2)."""
    alpha, beta, gamma, delta, nu = p[3], p[4], p[5], p[6], p[7]
    az = abs(z)
    zn1 = az ** (nu - 1.0) if az > 0.0 else (1.0 if nu == 1.0 else 0.0)
    zn = az ** nu
    s_v = 1.0 if v > 0.0 else (-1.0 if v < 0.0 else 0.0)
    s_z = 1.0 if z > 0.0 else (-1.0 if z < 0.0 else 0.0)
    g = alpha * v - beta * (gamma * abs(v) * zn1 * z + delta * v * zn)
    dg_dv = alpha - beta * (gamma * s_v * zn1 * z + delta * zn)
    dg_dz = -beta * (gamma * abs(v) * nu * zn1 + delta * v * nu * zn1 * s_z)
    return g, dg_dv, dg_dz


@numba.njit(cache=True)
def _integrate(u, h, p):
    """Newmark average acceleration for (y, ẏ), trapezoidal rule for z, one Newton solve per
    step on the unknowns (ÿ_{n+1}, z_{n+1}). Shape: u (n,) [N] -> y (n,) [m]."""
    m, c, k = p[0], p[1], p[2]
    n = u.size
    out = np.empty(n)
    y, v, z = 0.0, 0.0, 0.0
    a = (u[0] - c * v - k * y - z) / m
    out[0] = y
    for i in range(1, n):
        g0, _, _ = _g(v, z, p)
        a1, z1 = a, z
        for _ in range(50):
            v1 = v + 0.5 * h * (a + a1)
            y1 = y + h * v + 0.25 * h * h * (a + a1)
            g1, dgv, dgz = _g(v1, z1, p)
            r1 = m * a1 + c * v1 + k * y1 + z1 - u[i]
            r2 = z1 - z - 0.5 * h * (g0 + g1)
            j11 = m + 0.5 * c * h + 0.25 * k * h * h
            j21 = -0.25 * h * h * dgv
            j22 = 1.0 - 0.5 * h * dgz
            det = j11 * j22 - j21
            da = (r1 * j22 - r2) / det
            dz = (j11 * r2 - j21 * r1) / det
            a1 -= da
            z1 -= dz
            if abs(da) * h * h <= 1e-16 and abs(dz) <= 1e-12 * (1.0 + abs(z1)):
                break
        v1 = v + 0.5 * h * (a + a1)
        y = y + h * v + 0.25 * h * h * (a + a1)
        v, a, z = v1, a1, z1
        out[i] = y
    return out


def integrate(u: np.ndarray, h_s: float, system: BoucWen = BoucWen()) -> np.ndarray:
    """Integrate the system from rest.

    Parameters
    ----------
    u : ndarray, shape (n,)
        Force at the integration rate [N].
    h_s : float
        Integration step [s].

    Returns
    -------
    ndarray, shape (n,)
        Displacement [m] at the same instants.
    """
    p = np.array([system.m_kg, system.c_ns_per_m, system.k_n_per_m, system.alpha_n_per_m,
                  system.beta_per_m, system.gamma, system.delta, system.nu])
    return _integrate(np.ascontiguousarray(u, dtype=np.float64), float(h_s), p)


def multisine(rng: np.random.Generator, *, periods: int, rms_n: float = 50.0,
              band_hz: tuple[float, float] = (5.0, 150.0), upsample: int = UPSAMPLE) -> np.ndarray:
    """The benchmark's random-phase multisine at the integration rate, ``periods`` periods.

    Every line of the 8192-sample period from floor(5/f_res) to ceil(150/f_res) is excited
    with unit amplitude and a uniform random phase; the signal is scaled to ``rms_n``.
    Shape: (periods · 8192 · upsample,) [N].
    """
    n_int = PERIOD * upsample
    f_res = FS_HZ * upsample / n_int
    lines = np.arange(1, math.ceil(band_hz[1] / f_res) + 1)
    lines = lines[lines >= math.floor(band_hz[0] / f_res)]
    spectrum = np.zeros(n_int, dtype=complex)
    spectrum[lines] = np.exp(2j * np.pi * rng.random(lines.size))
    u = 2.0 * np.real(np.fft.ifft(spectrum))
    return np.tile(u * (rms_n / u.std()), periods)


def sweep(n_samples: int, *, amplitude_n: float = 50.0, band_hz: tuple[float, float] = (5.0, 150.0),
          upsample: int = UPSAMPLE) -> np.ndarray:
    """A linear sine sweep over ``band_hz`` lasting ``n_samples`` at 750 Hz, at the integration
    rate. Shape: (n_samples · upsample,) [N]."""
    fs = FS_HZ * upsample
    t = np.arange(n_samples * upsample) / fs
    duration = n_samples / FS_HZ
    f0, f1 = band_hz
    phase = 2 * np.pi * (f0 * t + 0.5 * (f1 - f0) / duration * t**2)
    return amplitude_n * np.sin(phase)


def band_limited_noise(rng: np.random.Generator, n: int, *, rms: float, band_hz: float,
                       fs_hz: float) -> np.ndarray:
    """Gaussian noise with a flat spectrum on 0–``band_hz``, scaled to ``rms``. Shape: (n,)."""
    spectrum = np.fft.rfft(rng.standard_normal(n))
    spectrum[np.fft.rfftfreq(n, 1.0 / fs_hz) > band_hz] = 0.0
    noise = np.fft.irfft(spectrum, n)
    return noise * (rms / noise.std())


def decimate(y: np.ndarray, upsample: int = UPSAMPLE) -> np.ndarray:
    """Low-pass and downsample by ``upsample``'s prime factors (2, 2, 5 for 20), each an order-30
    FIR with its delay compensated, as MATLAB's ``decimate(…, 'fir')``. Shape: (n,) -> (n/20,)."""
    from scipy.signal import decimate as sp_decimate

    for r in _prime_factors(upsample):
        y = sp_decimate(y, r, n=30, ftype="fir", zero_phase=True)
    return y


def _prime_factors(n: int) -> list[int]:
    out, p = [], 2
    while n > 1:
        while n % p == 0:
            out.append(p)
            n //= p
        p += 1
    return out


def simulate(u_fine: np.ndarray, *, keep: int, noise_rng: np.random.Generator | None = None,
             upsample: int = UPSAMPLE,
             system: BoucWen = BoucWen()) -> tuple[np.ndarray, np.ndarray]:
    """The benchmark's chain: integrate at 750·``upsample`` Hz (with the output noise when
    ``noise_rng`` is given), decimate, keep the first ``keep`` samples at 750 Hz.

    Returns
    -------
    (u, y) : ndarrays, shape (keep,)
        Force [N] and displacement [m] at 750 Hz.
    """
    if u_fine.size < (keep + 16) * upsample:
        raise ConfigError(f"the input needs at least {(keep + 16) * upsample} samples at the "
                          "integration rate to keep clear of the decimation filters' edge")
    fs = FS_HZ * upsample
    y = integrate(u_fine, 1.0 / fs, system)
    if noise_rng is not None:
        y = y + band_limited_noise(noise_rng, y.size, rms=NOISE_RMS_M, band_hz=NOISE_BAND_HZ,
                                   fs_hz=fs)
    return u_fine[::upsample][:keep].copy(), decimate(y, upsample)[:keep]


@dataclass(frozen=True)
class Records:
    """The three records of the benchmark at 750 Hz: name -> (u [N], y [m])."""

    train: tuple[np.ndarray, np.ndarray]
    test_multisine: tuple[np.ndarray, np.ndarray]
    test_sweep: tuple[np.ndarray, np.ndarray]


SWEEP_SAMPLES = 153_000  # the length of the benchmark's published sweep record (204 s)


def generate(seed: int = 0, *, train_periods: int = 5, sweep_samples: int = SWEEP_SAMPLES,
             noisy_tests: bool = False) -> Records:
    """Regenerate the benchmark's records.

    The training record is ``train_periods`` periods of one multisine realisation with the
    output noise; the multisine test is one period of another realisation (the benchmark's
    test record is 8192 samples); the sweep test is a 5–150 Hz linear sweep of 50 N amplitude
    over ``sweep_samples``. Test records are noise-free unless ``noisy_tests``. Each record
    is simulated from rest with one extra period (or 1 % more samples for the sweep) that is
    dropped after decimation.
    """
    if train_periods < 1 or sweep_samples < 100:
        raise ConfigError("the training record needs at least one period and the sweep at least "
                          "100 samples")
    rng = np.random.default_rng(seed)
    seeds = rng.integers(0, 2**63, size=5)
    noise = [np.random.default_rng(s) for s in seeds[2:]]
    u = multisine(np.random.default_rng(seeds[0]), periods=train_periods + 1)
    train = simulate(u, keep=train_periods * PERIOD, noise_rng=noise[0])
    u = multisine(np.random.default_rng(seeds[1]), periods=2)
    test_ms = simulate(u, keep=PERIOD, noise_rng=noise[1] if noisy_tests else None)
    extra = max(PERIOD // 8, sweep_samples // 100)
    u = np.concatenate([sweep(sweep_samples), np.zeros(extra * UPSAMPLE)])
    test_sw = simulate(u, keep=sweep_samples,
                       noise_rng=noise[2] if noisy_tests else None)
    return Records(train, test_ms, test_sw)


FILES = ("train", "test_multisine", "test_sweep")


def targets(out_dir, *, fmt: str = "csv", force: bool = False) -> list:
    """The files `write` would write; refuses (before any work) a format it does not know, or
    files that exist without ``force``."""
    from pathlib import Path

    if fmt not in ("csv", "parquet"):
        raise ConfigError(f"--format is csv or parquet, got {fmt!r}")
    paths = [Path(out_dir) / f"{name}.{fmt}" for name in FILES]
    existing = [str(p) for p in paths if p.exists()]
    if existing and not force:
        raise ConfigError(f"{', '.join(existing)} exist; choose another --out or pass --force")
    return paths


def write(records: Records, out_dir, *, fmt: str = "csv", force: bool = False) -> list:
    """Write ``out_dir/{train,test_multisine,test_sweep}.{csv|parquet}`` with the columns
    ``t_s, force_n, displacement_um`` (what ``workbench import`` reads with --time t_s
    --command force_n --displacement displacement_um). Each file is written to a temporary
    name and renamed, so a crash leaves no half-written record; existing files are kept
    unless ``force``. Returns the paths written."""
    import os

    import polars as pl

    paths = targets(out_dir, fmt=fmt, force=force)
    paths[0].parent.mkdir(parents=True, exist_ok=True)
    for name, path in zip(FILES, paths):
        u, y = getattr(records, name)
        frame = pl.DataFrame({"t_s": np.arange(u.size) / FS_HZ, "force_n": u,
                              "displacement_um": y * 1e6})
        tmp = path.with_name(f".{path.name}.tmp")
        try:
            frame.write_csv(tmp) if fmt == "csv" else frame.write_parquet(tmp)
            os.replace(tmp, path)
        finally:
            tmp.unlink(missing_ok=True)
    return paths
