"""The matrix exponential of the small matrices that discretise a plant or a tuner's model.

scipy.linalg.expm would do, but importing scipy.linalg costs a command-line trial 0.3 s
of start-up, for 4×4 matrices at most.
"""

from __future__ import annotations

import math

import numpy as np

TERMS = 20  # Taylor terms after scaling to ‖M‖₁ ≤ 1/2: the remainder is below 2⁻²¹/21! ≈ 1e-26


def expm(m: np.ndarray) -> np.ndarray:
    """e^M by scaling and squaring of its Taylor series.

    Parameters
    ----------
    m : ndarray, shape (n, n)
        A small square matrix (n ≤ 10 or so: the cost is 20 + log₂‖M‖ products).

    Returns
    -------
    ndarray, shape (n, n)
        e^M; within a few ulps × ‖e^M‖ of scipy.linalg.expm for the plants' matrices
        (tests/test_expm.py).
    """
    m = np.asarray(m, dtype=np.float64)
    if not np.isfinite(m).all():
        raise ValueError("expm of a matrix with a non-finite entry")
    d = _balance(m)
    out = _taylor(m * (d[None, :] / d[:, None]))  # D⁻¹ M D, whose e^ is D⁻¹ e^M D
    return out * (d[:, None] / d[None, :])


def _balance(m: np.ndarray, rounds: int = 20) -> np.ndarray:
    """Powers of two d with D⁻¹ M D's rows and columns of comparable norm (Parlett and
    Reinsch): a discretised resonance mixes x (µm) with x' (µm/s), entries 10¹⁰ apart,
    and scaling-and-squaring loses digits in proportion to that spread."""
    n = m.shape[0]
    d = np.ones(n)
    a = np.abs(m) * (1.0 - np.eye(n))
    for _ in range(rounds):
        changed = False
        for i in range(n):
            c = float((a[:, i] / d).sum()) * d[i]  # column i of D⁻¹ M D, off the diagonal
            r = float((a[i, :] * d).sum()) / d[i]  # row i
            if c == 0.0 or r == 0.0:
                continue
            f = 2.0 ** round(math.log2(r / c) / 2)
            if f != 1.0 and (c * f + r / f) < 0.95 * (c + r):
                d[i] *= f
                changed = True
        if not changed:
            break
    return d


def _taylor(m: np.ndarray) -> np.ndarray:
    norm = float(np.abs(m).sum(axis=0).max())
    k = max(0, math.ceil(math.log2(norm)) + 1) if norm > 0 else 0
    a = m / 2.0 ** k
    out = term = np.eye(m.shape[0])
    for i in range(1, TERMS + 1):
        term = term @ a / i
        out = out + term
    for _ in range(k):
        out = out @ out
    return out
