"""The second-order plant of `003_…` eq. (9), ``m ẍ + b ẋ + k x + d f_h(x) = d u + P``,
identified from a record for the IFTSMC's equivalent control (eq. 19).

Eq. 19 needs only the ratios to the input gain d, so the fit is the linear least-squares
regression ``u = (m/d) ẍ + (b/d) ẋ + (k/d) x + c`` over the record, with ẋ and ẍ from central
differences of the displacement smoothed by a zero-phase triangular window (differentiating
raw sensor noise twice would swamp ẍ); the command is smoothed by the same window, so the
filter leaves the linear relation intact. Hysteresis d·f_h(x) is left in the residual: the GRU
feedforward carries it (eq. 10). The ratios are refused when the fit is not physical (a
negative stiffness or damping), because eq. 19 would then feed the error back with the wrong
sign.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from workbench.errors import ConfigError


@dataclass(frozen=True)
class SecondOrder:
    """The ratios of eq. 9 to the input gain d, fitted by `fit_second_order` (units per
    field; ``offset_v`` is the fit's constant c, V; ``smoothing_s`` the window used, s)."""

    m_over_d: float    # V·s²/µm
    b_over_d: float    # V·s/µm
    k_over_d: float    # V/µm
    offset_v: float
    r2: float          # share of the command's variance the linear part explains
    smoothing_s: float

    def as_dict(self) -> dict:
        """The fields by name."""
        return asdict(self)


def _smooth(x: np.ndarray, n: int) -> np.ndarray:
    if n <= 1:
        return x
    kernel = np.ones(n) / n
    padded = np.pad(x, (n, n), mode="edge")
    once = np.convolve(padded, kernel, mode="same")
    return np.convolve(once, kernel, mode="same")[n:-n]  # twice: a triangular window


def fit_second_order(segments: list[tuple[np.ndarray, np.ndarray]], rate_hz: float, *,
                     smoothing_s: float = 1e-3) -> SecondOrder:
    """``segments``: (displacement µm, command V) records at ``rate_hz``.

    Parameters
    ----------
    segments : list of (x, u)
        Each a pair of (n_i,) arrays: displacement x [µm] and command u [V], one contiguous
        record; one shorter than 4·n + 3 samples (n the window in samples) is skipped.
    rate_hz : float
        Their sample rate, Hz.
    smoothing_s : float
        Width of each of the two boxcar passes of the triangular window, s.

    Returns
    -------
    SecondOrder
        m/d [V·s²/µm], b/d [V·s/µm], k/d [V/µm], the offset [V] and the R² of the fit.
    """
    dt = 1.0 / rate_hz
    n = max(1, round(smoothing_s * rate_hz))
    rows, targets = [], []
    for x, u in segments:
        if x.size < 4 * n + 3:
            continue
        # the same linear filter on both sides leaves the linear ODE as it is
        xs = _smooth(np.asarray(x, dtype=np.float64), n)
        us = _smooth(np.asarray(u, dtype=np.float64), n)
        v = np.gradient(xs, dt)
        a = np.gradient(v, dt)
        keep = slice(2 * n, x.size - 2 * n)  # the ends of a smoothed record are biased
        rows.append(np.stack([a[keep], v[keep], xs[keep], np.ones(xs[keep].size)], axis=1))
        targets.append(us[keep])
    if not rows:
        raise ConfigError("too few samples to identify the second-order plant of eq. 9")
    A, y = np.concatenate(rows), np.concatenate(targets)
    scale = np.abs(A).max(axis=0)
    scale[scale == 0] = 1.0
    coef, *_ = np.linalg.lstsq(A / scale, y, rcond=None)
    coef /= scale
    residual = y - A @ coef
    r2 = float(1.0 - residual.var() / y.var()) if y.var() > 0 else 0.0
    m, b, k, c = (float(v) for v in coef)
    if not (k > 0 and b >= 0):
        raise ConfigError(f"the second-order fit of eq. 9 is not physical (k/d = {k:.3g} V/µm, "
                          f"b/d = {b:.3g} V·s/µm); the record does not excite the stage enough")
    return SecondOrder(max(m, 0.0), b, k, c, r2, smoothing_s)
