"""The input delay a record shows: how many periods pass before a command reaches the reading.

A linear ARX model, A(q) y = q⁻ⁿᵏ B(q) u + c, is fitted by least squares for nk = 0 … 3 on the
same rows (`fit_arx`); the delay is the nk of the lowest residual where that is at least 2 %
below the residual without a delay, and 0 otherwise (`input_delay`). A command that does not
reach the reading within its period only adds noise to the nk = 0 fit; one that does (a stage
that responds within the period, as a piezo stack on a kHz amplifier) is lost by a delayed
fit. Whether a record can show a delay at all depends on its bandwidth: a 1–200 Hz multisine
at 10 kHz moves the phase by 7° at its top frequency per period of delay, and the fits for
nk = 0 … 3 on `p753` differ by under 2 % (1.585 … 1.608 nm): no delay is read into it. On the
`duhem_stage` plugin at 1 kHz (a reading one period late, a 0.5–100 Hz multisine) nk = 1 fits
7 % better than nk = 0 (64.4 against 68.9 nm).

An input–output record cannot tell where the delay sits: in the actuator (the stage moves
late) or in the reading (the stage moved, the reading shows it late). The workbench takes it as
the reading's latency (`workbench train narmax` records it so in the artifact): a piezo
stack's amplifier and mechanics respond within microseconds, while sensor electronics, digital
filters and links are where whole periods of delay come from (`000_…`'s self-sensing feedback
arrives one period late).
"""

from __future__ import annotations

import math

import numpy as np

from workbench.errors import ConfigError, LogFormatError

MAX_DELAY = 3
TOLERANCE = 0.02
ORDERS = (3, 3)


def _regressors(u: np.ndarray, y: np.ndarray, na: int, nb: int, nk: int, start: int):
    n = y.size - start
    cols = [-y[start - i:start - i + n] for i in range(1, na + 1)]
    cols += [u[start - nk - j:start - nk - j + n] for j in range(nb + 1)]
    return np.column_stack(cols + [np.ones(n)]), y[start:]


def fit_arx(segments: list[tuple[np.ndarray, np.ndarray]], *, na: int, nb: int, nk: int
            ) -> tuple[np.ndarray, np.ndarray, float]:
    """Least-squares ARX with an intercept over ``segments`` of (u (n,), y (n,)), never across
    two; returns (a (na + 1,) with a[0] = 1, b (nk + nb + 1,) with nk leading zeros, the
    residual RMS in y's unit)."""
    start = max(na, nk + nb, MAX_DELAY + nb)  # the same rows for every nk: comparable fits
    parts = [_regressors(np.asarray(u, float), np.asarray(y, float), na, nb, nk, start)
             for u, y in segments if len(y) > start]
    rows = sum(p[1].size for p in parts)
    if rows <= 4 * (na + nb + 2):
        raise ConfigError(f"finding the input delay needs more than {4 * (na + nb + 2) + start} "
                          f"samples in a segment; got {rows} rows")
    X = np.vstack([p[0] for p in parts])
    Y = np.concatenate([p[1] for p in parts])
    theta, *_ = np.linalg.lstsq(X, Y, rcond=None)
    residual = float(np.sqrt(np.mean((X @ theta - Y) ** 2)))
    a = np.concatenate([[1.0], theta[:na]])
    b = np.concatenate([np.zeros(nk), theta[na:na + nb + 1]])
    return a, b, residual


def fits_by_delay(segments, *, na: int = ORDERS[0], nb: int = ORDERS[1]) -> list:
    """`fit_arx` for nk = 0 … MAX_DELAY."""
    return [fit_arx(segments, na=na, nb=nb, nk=nk) for nk in range(MAX_DELAY + 1)]


def input_delay(segments, *, na: int = ORDERS[0], nb: int = ORDERS[1]) -> tuple[int, list]:
    """(nk, the residual RMS of each nk = 0 … MAX_DELAY): the best-fitting nk where it beats
    nk = 0 by TOLERANCE, else 0."""
    residuals = [f[2] for f in fits_by_delay(segments, na=na, nb=nb)]
    best = int(np.argmin(residuals))
    return (best if residuals[best] < (1 - TOLERANCE) * residuals[0] else 0), residuals


def model_latency(model) -> dict | None:
    """The reading-latency record a model artifact carries (``s`` [s], ``source``, ``detail``);
    None for an artifact from before it was recorded. An artifact is not trusted: a value that
    is not a latency of 0–1 s is refused."""
    artifact = getattr(model, "artifact", None) or {}
    record = artifact.get("latency")
    if not isinstance(record, dict) or record.get("s") is None:
        return None
    s = record["s"]
    if not (isinstance(s, (int, float)) and math.isfinite(s) and 0 <= s <= 1.0):
        raise LogFormatError(f"the model's latency record s = {s!r} is not a latency of 0–1 s; "
                             "train the model again")
    return record
