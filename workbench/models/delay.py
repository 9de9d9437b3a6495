"""The input delay a record shows: how many periods pass before a command reaches the reading.

`input_delay` estimates the response of the reading's increments to the command's increments
at lags 0 … 3 by cross-correlation after prewhitening (an AR(6) model of Δu fitted by least
squares and applied to Δu and Δy alike, so that a smooth excitation's own correlation does not
smear the lags): h(j) = Σ ε_y(k) ε_u(k − j) / Σ ε_u². The delay is the first lag whose
|h(j)| reaches 30 % of the largest: earlier lags carry no command through. The stage's own
dynamics spread the response over later lags but leave h(0) large where the stage responds
within the period: measured on 6 s of held random steps, h(0 … 3)/max is 1, 0.61, 0.62,
−0.04 on `p753` (10 kHz; delay 0), −0.15, 1, 0.20, −0.22 on `duhem_stage` (1 kHz, a reading
one period late; delay 1), 0.02, −0.02, 1, 0.20 on `tests/stages/late_stage.py` (two periods,
5 % three; delay 2), and 0.65, 1, 0.82, 0.62 on `midperiod_stage` (a 60 Hz amplifier: slow,
not late; delay 0). (A residual comparison of ARX fits at nk = 0 … 3 could not tell them apart:
a hysteretic record's residual is mostly the hysteresis, and the fits differ by under 2 %.)

An input–output record cannot tell where the delay sits: in the actuator (the stage moves
late) or in the reading (the stage moved, the reading shows it late). The workbench takes it as
the reading's latency (`workbench train narmax` records it so in the artifact): a piezo
stack's amplifier and mechanics respond within microseconds, while sensor electronics, digital
filters and links are where whole periods of delay come from (`000_…`'s self-sensing feedback
arrives one period late). A plant that knows better declares its latency
(`PlantInfo.latency_s`), and a declared latency wins.

`fit_arx` is the least-squares ARX fit the robust tuner's linearised twin uses.
"""

from __future__ import annotations

import math

import numpy as np

from workbench.errors import ConfigError, LogFormatError

MAX_DELAY = 3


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
    start = max(na, nk + nb)
    parts = [_regressors(np.asarray(u, float), np.asarray(y, float), na, nb, nk, start)
             for u, y in segments if len(y) > start]
    rows = sum(p[1].size for p in parts)
    if rows <= 4 * (na + nb + 2):
        raise ConfigError(f"an ARX fit needs more than {4 * (na + nb + 2) + start} samples in "
                          f"a segment; got {rows} rows")
    X = np.vstack([p[0] for p in parts])
    Y = np.concatenate([p[1] for p in parts])
    theta, *_ = np.linalg.lstsq(X, Y, rcond=None)
    residual = float(np.sqrt(np.mean((X @ theta - Y) ** 2)))
    a = np.concatenate([[1.0], theta[:na]])
    b = np.concatenate([np.zeros(nk), theta[na:na + nb + 1]])
    return a, b, residual


def _increments(segments, order: int):
    """Per segment, (Δu, Δy) after the AR(``order``) prewhitening filter fitted on every Δu."""
    pairs = [(np.diff(np.asarray(u, float)), np.diff(np.asarray(y, float)))
             for u, y in segments if len(u) > 4 * order]
    if not pairs:
        raise ConfigError(f"finding the input delay needs a segment of more than {4 * order} "
                          "samples")

    def lagged(x):
        return np.column_stack([x[order - i - 1:x.size - i - 1] for i in range(order)])

    X = np.vstack([lagged(du) for du, _ in pairs])
    target = np.concatenate([du[order:] for du, _ in pairs])
    a, *_ = np.linalg.lstsq(X, target, rcond=None)
    return [(du[order:] - lagged(du) @ a, dy[order:] - lagged(dy) @ a) for du, dy in pairs]


def input_delay(segments, *, order: int = 6, share: float = 0.3) -> tuple[int, list]:
    """(nk, h(0 … MAX_DELAY) / max|h|): the first lag whose prewhitened response reaches
    ``share`` of the largest (see the module docstring)."""
    pairs = _increments(segments, order)
    energy = sum(float(np.dot(eu, eu)) for eu, _ in pairs)
    if not energy > 0:
        raise ConfigError("finding the input delay needs a command that changes")
    h = np.array([sum(float(np.dot(ey[j:], eu[:eu.size - j])) for eu, ey in pairs) / energy
                  for j in range(MAX_DELAY + 1)])
    peak = float(np.max(np.abs(h)))
    if not peak > 0:
        return 0, [0.0] * h.size
    rel = h / peak
    return int(np.flatnonzero(np.abs(rel) >= share)[0]), [float(v) for v in rel]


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
