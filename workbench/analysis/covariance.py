"""Parameter covariance of a least-squares fit from its Jacobian: cov θ̂ ≈ σ² (JᵀJ)⁻¹.

For residuals e(θ) (N rows) minimised at θ̂ with Jacobian J = ∂e/∂θ, σ² = eᵀe / (N − d) is the
residual variance and σ²(JᵀJ)⁻¹ the asymptotic covariance of θ̂ (Ljung, *System
Identification*, 2nd ed., §9.3; Gauss–Newton). It assumes white residuals: for a simulation-
error fit the residual is coloured and this underestimates the spread — read it with the
residual ACF beside it. Frozen parameters get no (None) standard error. When JᵀJ is singular
(a network's symmetries and saturated neurons make it so) the inverse is the pseudo-inverse:
the standard errors are those of the identifiable subspace only, ``rank`` < ``fitted`` says
how many directions the data do not determine, and the condition number how ill posed θ̂ is.
"""

from __future__ import annotations

import numpy as np

FULL_MATRIX_MAX = 20  # parameters up to which the whole covariance matrix is kept in JSON


def jacobian_covariance(J: np.ndarray, e: np.ndarray, *,
                        frozen: np.ndarray | None = None) -> dict:
    """Standard errors and conditioning of θ̂ from J and e at the final iterate.

    Parameters
    ----------
    J : ndarray, shape (N, d)
        Jacobian of the residuals at θ̂ (residual unit per parameter unit).
    e : ndarray, shape (N,)
        Residuals at θ̂.
    frozen : ndarray of bool, shape (d,), optional
        Parameters not fitted (held fixed): no standard error.

    Returns
    -------
    dict
        ``parameters`` d, ``rows`` N, ``sigma2`` (residual unit²), ``std_errors`` (shape (d,),
        parameter units; None for frozen ones), ``condition_number`` of JᵀJ over the
        fitted parameters, and ``covariance`` (d × d) only when d ≤ FULL_MATRIX_MAX.
    """
    J, e = np.asarray(J, dtype=np.float64), np.asarray(e, dtype=np.float64)
    n, d = J.shape
    free = np.ones(d, dtype=bool) if frozen is None else ~np.asarray(frozen, dtype=bool)
    k = int(free.sum())
    if n <= k:
        raise ValueError(f"{n} residuals cannot give the covariance of {k} parameters")
    sigma2 = float(e @ e) / (n - k)
    Jf = J[:, free]
    w, V = np.linalg.eigh(Jf.T @ Jf)  # JᵀJ = V diag(w) Vᵀ: d × d, cheap for N ≫ d
    tol = w[-1] * max(n, k) * np.finfo(float).eps if w.size and w[-1] > 0 else 0.0
    ok = w > tol
    inv = (V[:, ok] / w[ok]) @ V[:, ok].T
    cov = np.full((d, d), np.nan)
    cov[np.ix_(free, free)] = sigma2 * inv
    se = np.full(d, np.inf)
    se[free] = np.sqrt(np.maximum(np.diag(inv), 0.0) * sigma2)
    cond = float(w[-1] / w[0]) if w.size and w[0] > 0 else float("inf")
    out = {"parameters": d, "fitted": k, "rows": n, "sigma2": sigma2,
           "std_errors": [float(x) if np.isfinite(x) else None for x in se],
           "condition_number": cond, "rank": int(ok.sum())}
    if d <= FULL_MATRIX_MAX:
        out["covariance"] = np.where(np.isnan(cov), None, cov).tolist()
    return out
