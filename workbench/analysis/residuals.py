"""Residual tests: auto-correlation of the residual and input–residual cross-correlation.

A model that has captured the dynamics leaves a residual that is white and uncorrelated with
past inputs (Ljung, *System Identification*, 2nd ed., §16.6). Under that hypothesis each
normalised correlation estimate at a lag ≠ 0 is approximately N(0, 1/N), so ±1.96/√N bounds
95 % of them. The verdicts are portmanteau tests at the 5 % level rather than a count of
lags outside (with 50 lags, 4 outside happens by chance one time in four): Ljung–Box
Q = N(N+2) Σ_{τ=1..L} ρ²_ee(τ)/(N−τ) against χ²(L), and N Σ_τ ρ²_ue(τ) over the 2L+1 CCF lags
against χ²(2L+1) (Ljung, eq. 16.62–16.65); the χ² quantile is Wilson–Hilferty's.
"""

from __future__ import annotations

import numpy as np


def _xcorr(a: np.ndarray, b: np.ndarray, max_lag: int) -> np.ndarray:
    """r_ab(τ) = Σ_k a(k+τ) b(k) / N for τ = −max_lag … max_lag (biased estimate, FFT)."""
    n = a.size
    size = 1 << int(np.ceil(np.log2(2 * n - 1)))
    full = np.fft.irfft(np.fft.rfft(a, size) * np.conj(np.fft.rfft(b, size)), size) / n
    return np.concatenate([full[size - max_lag:], full[:max_lag + 1]])


def _chi2_95(dof: int) -> float:
    """95 % quantile of χ²(dof), Wilson–Hilferty (relative error < 1e-3 for dof ≥ 10)."""
    c = 2.0 / (9.0 * dof)
    return dof * (1.0 - c + 1.6448536 * np.sqrt(c))**3


def correlations(residual: np.ndarray, inputs: np.ndarray, *, max_lag: int = 50) -> dict:
    """Normalised residual ACF and input–residual CCF with their 95 % bounds.

    Parameters
    ----------
    residual : ndarray, shape (N,)
        Model error e = ŷ − y (any unit; the mean is removed).
    inputs : ndarray, shape (N,)
        Input u over the same samples (the mean is removed).
    max_lag : int
        Largest lag in samples (clipped to N − 1).

    Returns
    -------
    dict
        ``lags`` (0 … L) and ``acf`` (ρ_ee(τ), ρ_ee(0) = 1); ``ccf_lags`` (−L … L) and ``ccf``
        (ρ_ue(τ) = Σ e(k+τ) u(k) / (N σ_e σ_u), τ > 0: the residual after the input); ``bound``
        = 1.96/√N; ``acf_outside`` / ``ccf_outside``: the fraction of lags (ACF without τ = 0)
        beyond the bound; ``white`` / ``independent``: the portmanteau tests pass (``q_acf``,
        ``q_ccf`` and their 95 % thresholds beside them).
    """
    e = np.asarray(residual, dtype=np.float64)
    u = np.asarray(inputs, dtype=np.float64)
    if e.shape != u.shape or e.ndim != 1 or e.size < 3:
        raise ValueError(f"residual and input must be equal 1-D arrays of ≥ 3 samples, got "
                         f"{e.shape} and {u.shape}")
    e, u = e - e.mean(), u - u.mean()
    max_lag = int(min(max_lag, e.size - 1))
    se, su = float(np.sqrt(np.mean(e**2))), float(np.sqrt(np.mean(u**2)))
    acf = _xcorr(e, e, max_lag)[max_lag:] / se**2 if se > 0 else np.zeros(max_lag + 1)
    ccf = _xcorr(e, u, max_lag) / (se * su) if se > 0 and su > 0 else np.zeros(2 * max_lag + 1)
    bound = 1.96 / np.sqrt(e.size)
    acf_out = float(np.mean(np.abs(acf[1:]) > bound)) if max_lag else 0.0
    ccf_out = float(np.mean(np.abs(ccf) > bound))
    n, tau = e.size, np.arange(1, max_lag + 1)
    q_acf = float(n * (n + 2) * np.sum(acf[1:]**2 / (n - tau))) if max_lag else 0.0
    q_ccf = float(n * np.sum(ccf**2))
    lim_acf, lim_ccf = (_chi2_95(max_lag) if max_lag else 0.0), _chi2_95(2 * max_lag + 1)
    return {"lags": np.arange(max_lag + 1), "acf": acf,
            "ccf_lags": np.arange(-max_lag, max_lag + 1), "ccf": ccf, "bound": float(bound),
            "acf_outside": acf_out, "ccf_outside": ccf_out, "q_acf": q_acf,
            "q_acf_95": float(lim_acf), "q_ccf": q_ccf, "q_ccf_95": float(lim_ccf),
            "white": q_acf <= lim_acf, "independent": q_ccf <= lim_ccf, "samples": int(n)}
