"""Zero the leading rows of a kernel's scratch array, in loops.

Numba compiles a slice assignment such as ``d2Y[:N2, :, :] = 0.0`` through its general
broadcasting setitem, seconds of compile time each (the multi-step NMPC's solve, rid of five
slice copies, went from 17–19 s to 4.7 s). The NARMAX kernels call these instead.
"""

from __future__ import annotations

import numba


@numba.njit(cache=True)
def zero1(a, n):
    """a[:n] ← 0 for a 1-D array."""
    for i in range(n):
        a[i] = 0.0


@numba.njit(cache=True)
def zero2(a, n):
    """a[:n, :] ← 0 for a 2-D array."""
    for i in range(n):
        for j in range(a.shape[1]):
            a[i, j] = 0.0


@numba.njit(cache=True)
def zero3(a, n):
    """a[:n, :, :] ← 0 for a 3-D array."""
    for i in range(n):
        for j in range(a.shape[1]):
            for k in range(a.shape[2]):
                a[i, j, k] = 0.0
