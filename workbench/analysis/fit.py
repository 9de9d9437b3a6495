"""Goodness-of-fit figures of a simulated (or predicted) output against the measured one."""

from __future__ import annotations

import numpy as np


def fit_figures(predicted: np.ndarray, measured: np.ndarray) -> dict[str, float]:
    """NRMS, range-normalised RMS and fit % of ``predicted`` against ``measured``.

    Parameters
    ----------
    predicted, measured : ndarray, shape (N,)
        Model output and measured output, same unit.

    Returns
    -------
    dict
        ``rms`` (unit), ``nrms`` = RMS(e) / σ(y) (the system-identification NRMS: 1 is the
        score of predicting the mean), ``nrmse_range`` = RMS(e) / (max y − min y) and
        ``fit_percent`` = 100 (1 − ‖e‖ / ‖y − ȳ‖) = 100 (1 − NRMS). A constant measured output
        gives NaN for the normalised figures (nothing to normalise by).
    """
    y = np.asarray(measured, dtype=np.float64)
    e = np.asarray(predicted, dtype=np.float64) - y
    if e.size == 0:
        nan = float("nan")
        return {"rms": nan, "nrms": nan, "nrmse_range": nan, "fit_percent": nan}
    rms = float(np.sqrt(np.mean(e**2)))
    sigma = float(np.std(y))
    span = float(np.ptp(y))
    nrms = rms / sigma if sigma > 0 else float("nan")
    return {"rms": rms, "nrms": nrms,
            "nrmse_range": rms / span if span > 0 else float("nan"),
            "fit_percent": 100.0 * (1.0 - nrms)}
