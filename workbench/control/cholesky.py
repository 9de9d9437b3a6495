"""Cholesky factorisation and solve for the small dense systems of the predictive controllers'
Levenberg–Marquardt steps (H + λI, GᵀG + λI: n = the control horizon, under 64).

Plain loops, not ``np.linalg``: numba's LAPACK and matrix-product bindings added ≈ 5 s to the
multi-step solve's compile (23 → 17–19 s), these well under one; and the factorisation's
success is the positive-definiteness test Algorithm 2 asks for.
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True)
def cholesky(M, L):
    """L Lᵀ = M, into the lower triangle of ``L`` (n, n); False when M is not positive
    definite."""
    n = M.shape[0]
    for i in range(n):
        for j in range(i + 1):
            s = M[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            if i == j:
                if not s > 0.0:
                    return False
                L[i, i] = np.sqrt(s)
            else:
                L[i, j] = s / L[j, j]
    return True


@numba.njit(cache=True)
def chol_solve(L, b, out):
    """``out`` ← M⁻¹ b for M = L Lᵀ (`cholesky`'s factor): forward, then back substitution."""
    n = b.size
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= L[i, k] * out[k]
        out[i] = s / L[i, i]
    for i in range(n - 1, -1, -1):
        s = out[i]
        for k in range(i + 1, n):
            s -= L[k, i] * out[k]
        out[i] = s / L[i, i]
