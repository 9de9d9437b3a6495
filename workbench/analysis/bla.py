"""The best linear approximation (BLA) from periodic multisine data: the robust method of
Pintelon & Schoukens (*System Identification: A Frequency Domain Approach*, 2nd ed., 2012,
§4.3; Schoukens, Pintelon & Rolain, *Mastering System Identification in 100 Exercises*, 2012,
§3.7).

Data: M realisations (random-phase multisines with independent phases, same amplitude
spectrum and period N) × P steady-state periods each. At each excited line k:

- Ū[m](k), Ȳ[m](k): the DFT of each period averaged over the P periods;
  G[m](k) = Ȳ[m](k) / Ū[m](k);
- noise variance of G[m]: σ²_n[m](k) = Σ_p |Y[m,p](k) − Ȳ[m](k)|² / (P(P−1) |Ū[m](k)|²)
  (the period-to-period variation: noise is not periodic, nonlinear distortion is);
- G_BLA(k) = mean_m G[m](k), σ²_BLA,n(k) = Σ_m σ²_n[m](k) / M² (noise on the mean) and, when
  M ≥ 2, σ²_BLA(k) = Σ_m |G[m](k) − G_BLA(k)|² / (M(M−1)) (total: noise + stochastic nonlinear
  distortion); the distortion's variance on the mean is σ²_BLA − σ²_BLA,n.

What one realisation (M = 1) can and cannot separate: the period-to-period variation still
gives the noise level, but the stochastic nonlinear distortion at the excited lines is periodic
like the linear response, so it is *inside* G[1] and cannot be told apart from it — σ²_BLA is
not available. One realisation does show nonlinear distortion where nothing was excited: at the
non-excited lines (below and above the band) the period average holds only nonlinear
contributions plus noise/P, so their level against the noise level is the distortion that one
record can show (`out_of_band`). A multisine that excites every line of its band has no
detection lines inside the band, so that figure is a lower bound on the in-band distortion.
"""

from __future__ import annotations

import numpy as np


def periods_of(x: np.ndarray, n_period: int, periods: int, *, drop: int = 0) -> np.ndarray:
    """The last ``periods − drop`` whole periods of ``x`` as shape (P, N)."""
    x = np.asarray(x, dtype=np.float64)
    if x.size < n_period * periods:
        raise ValueError(f"{x.size} samples hold fewer than {periods} periods of {n_period}")
    x = x[:n_period * periods].reshape(periods, n_period)
    return x[drop:]


def robust_bla(u: np.ndarray, y: np.ndarray, lines: np.ndarray) -> dict:
    """Robust BLA and its variances at the excited ``lines``.

    Parameters
    ----------
    u, y : ndarray, shape (M, P, N)
        Input and output: M realisations × P steady-state periods × N samples a period
        (P ≥ 2 for a noise estimate).
    lines : ndarray of int, shape (F,)
        DFT bins (of an N-sample period) that the multisine excites.

    Returns
    -------
    dict
        ``lines``; ``G`` (complex, shape (F,), output unit per input unit); ``var_noise``
        (σ²_BLA,n, shape (F,)); ``var_total`` (σ²_BLA, shape (F,), or None when M = 1);
        ``var_distortion`` (σ²_BLA − σ²_BLA,n clipped at 0, or None); ``out_of_band``: the
        non-excited lines' mean power of Ȳ against their noise power (``ratio_db``), from every
        realisation; ``realisations`` M and ``periods`` P.
    """
    u, y = np.asarray(u, dtype=np.float64), np.asarray(y, dtype=np.float64)
    if u.ndim != 3 or u.shape != y.shape:
        raise ValueError(f"u and y must both be (M, P, N), got {u.shape} and {y.shape}")
    M, P, N = u.shape
    if P < 2:
        raise ValueError("the noise level needs at least 2 steady-state periods")
    lines = np.asarray(lines, dtype=np.int64)
    U, Y = np.fft.rfft(u, axis=2), np.fft.rfft(y, axis=2)  # (M, P, N/2+1)
    Um, Ym = U.mean(axis=1), Y.mean(axis=1)
    var_Ym = np.sum(np.abs(Y - Ym[:, None, :])**2, axis=1) / (P * (P - 1))  # (M, bins)
    Gm = Ym[:, lines] / Um[:, lines]
    var_n_m = var_Ym[:, lines] / np.abs(Um[:, lines])**2
    G = Gm.mean(axis=0)
    var_noise = var_n_m.sum(axis=0) / M**2
    var_total = var_dist = None
    if M >= 2:
        var_total = np.sum(np.abs(Gm - G)**2, axis=0) / (M * (M - 1))
        var_dist = np.maximum(var_total - var_noise, 0.0)
    return {"lines": lines, "G": G, "var_noise": var_noise, "var_total": var_total,
            "var_distortion": var_dist, "out_of_band": _out_of_band(Ym, var_Ym, lines),
            "realisations": M, "periods": P}


def _out_of_band(Ym: np.ndarray, var_Ym: np.ndarray, lines: np.ndarray) -> dict:
    """Power of the period-averaged output at the non-excited bins (DC excluded) against the
    noise power on that average: 0 dB is noise only; above it, nonlinear distortion."""
    mask = np.ones(Ym.shape[1], dtype=bool)
    mask[0] = False
    mask[lines] = False
    if not mask.any():
        return {"bins": 0, "power": float("nan"), "noise_power": float("nan"),
                "ratio_db": float("nan")}
    power = float(np.mean(np.abs(Ym[:, mask])**2))
    noise = float(np.mean(var_Ym[:, mask]))
    ratio = 10 * np.log10(power / noise) if noise > 0 else float("inf")
    return {"bins": int(mask.sum()), "power": power, "noise_power": noise,
            "ratio_db": float(ratio)}


def summary(bla: dict, rate_hz: float, n_period: int) -> dict:
    """JSON-ready BLA: frequencies in Hz, |G| in dB, phase in degrees, levels in dB.

    Levels are standard deviations on the BLA estimate, in dB of the same unit as |G|
    (20 log10 σ). ``noise_db`` / ``distortion_db`` medians over the band summarise them.
    """
    f_hz = bla["lines"] * rate_hz / n_period
    db = lambda v: 10 * np.log10(np.maximum(v, 1e-300))  # noqa: E731 (variance → dB)
    out = {"f_hz": f_hz.tolist(), "magnitude_db": (20 * np.log10(np.abs(bla["G"]))).tolist(),
           "phase_deg": np.degrees(np.unwrap(np.angle(bla["G"]))).tolist(),
           "noise_db": db(bla["var_noise"]).tolist(), "realisations": bla["realisations"],
           "periods": bla["periods"], "out_of_band": bla["out_of_band"]}
    mag = 20 * np.log10(np.abs(bla["G"]))
    out["median_snr_db"] = float(np.median(mag - db(bla["var_noise"])))
    if bla["var_total"] is not None:
        out["total_db"] = db(bla["var_total"]).tolist()
        out["distortion_db"] = db(bla["var_distortion"]).tolist()
        out["median_distortion_over_noise_db"] = float(np.median(
            db(bla["var_distortion"]) - db(bla["var_noise"])))
    return out
