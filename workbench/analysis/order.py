"""ARX order selection by Akaike's criteria over a grid of (na, nb).

Model (the house ARX convention, `workbench.models.arx`): y(k) = Σ_{i=1..na} a_i y(k−i) +
Σ_{j=0..nb} b_j u(k−nk−j) + c, fitted by least squares. With V = the mean squared one-step
residual over N rows and d = na + nb + 2 parameters (the constant included):

- AIC = N ln V + 2d (Akaike 1974; Ljung, *System Identification*, 2nd ed., eq. 16.33),
- FPE = V (1 + d/N) / (1 − d/N) (Akaike 1969; Ljung eq. 16.32).

Every candidate is fitted on the same rows (those of the largest lags), so the criteria
compare like with like.
"""

from __future__ import annotations

import numpy as np


def _rows(u: np.ndarray, y: np.ndarray, na: int, nb: int, nk: int, start: int):
    k = np.arange(start, u.size)
    cols = [y[k - i] for i in range(1, na + 1)] + [u[k - nk - j] for j in range(nb + 1)]
    return np.column_stack(cols + [np.ones(k.size)]), y[k]


def select_arx(records: list[tuple[np.ndarray, np.ndarray]], *, na_max: int = 6,
               nb_max: int = 6, nk: int = 0) -> dict:
    """AIC and FPE of every ARX(na, nb) with 1 ≤ na ≤ na_max, 0 ≤ nb ≤ nb_max.

    Parameters
    ----------
    records : list of (u, y), each ndarray of shape (N_r,)
        Input and output records (concatenated as rows, never across a record's edge).
    nk : int
        Input delay in samples.

    Returns
    -------
    dict
        ``candidates``: list of {na, nb, parameters, V, aic, fpe}; ``aic`` / ``fpe``: the
        selected {na, nb}; ``rows`` N.
    """
    start = max(na_max, nk + nb_max)
    if not records or all(u.size <= start + 1 for u, _ in records):
        raise ValueError(f"ARX order selection needs records longer than {start + 1} samples")
    out = []
    for na in range(1, na_max + 1):
        for nb in range(nb_max + 1):
            parts = [_rows(np.asarray(u, float), np.asarray(y, float), na, nb, nk, start)
                     for u, y in records if u.size > start + 1]
            X = np.concatenate([p[0] for p in parts])
            t = np.concatenate([p[1] for p in parts])
            theta, *_ = np.linalg.lstsq(X, t, rcond=None)
            r = t - X @ theta
            n, d = t.size, X.shape[1]
            V = float(r @ r) / n
            out.append({"na": na, "nb": nb, "parameters": d, "V": V,
                        "aic": n * np.log(V) + 2 * d if V > 0 else -np.inf,
                        "fpe": V * (1 + d / n) / (1 - d / n) if n > d else np.inf})
    best = lambda key: min(out, key=lambda c: c[key])  # noqa: E731
    return {"candidates": out, "aic": {k: best("aic")[k] for k in ("na", "nb")},
            "fpe": {k: best("fpe")[k] for k in ("na", "nb")}, "rows": int(n), "nk": nk}
