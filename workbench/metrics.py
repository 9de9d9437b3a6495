"""Figures of merit computed the same way everywhere (tests, tools, reports).

The measured tracking error compares each reading with the reference at the instant the
reading measured the stage: a reading with latency L that arrives at t_k is scored against
r(t_k − L) (`reference_at_readings`, `ReadingInstants` for a stream of blocks), so that a
late sensor neither hides a stage that runs ahead of the reference nor penalises one that
follows it. The true error (a simulator's ``true_displacement`` at t_k) is scored against
r(t_k).
"""

from __future__ import annotations

import math

import numpy as np


def hysteresis_loop(input_v: np.ndarray, output_um: np.ndarray, *,
                    points: int = 400) -> tuple[float, float]:
    """(peak-to-peak output, loop width) of one closed input-output cycle.

    Loop width is PI's figure: the largest gap between the rising and falling branches at the
    same input, as a fraction of the peak-to-peak output. Shape: input_v, output_um (n,).
    """
    rising = np.gradient(input_v) > 0
    span = np.ptp(input_v)
    grid = np.linspace(input_v.min() + 0.01 * span, input_v.max() - 0.01 * span, points)
    branches = []
    for sel in (rising, ~rising):
        order = np.argsort(input_v[sel])
        branches.append(np.interp(grid, input_v[sel][order], output_um[sel][order]))
    travel = float(np.ptp(output_um))
    return travel, float(np.max(np.abs(branches[0] - branches[1])) / travel)


def errors(predicted: np.ndarray, measured: np.ndarray) -> dict[str, float]:
    """RMSE, MAE, MAX (absolute), NRMSE and fit of ``predicted`` against ``measured``.

    NRMSE is the RMSE over the measured range (max − min) — a scale a reader of the papers'
    µm tables can place; fit % = 100·(1 − ‖e‖/‖y − ȳ‖) is the system-identification figure.
    """
    e = np.asarray(predicted, dtype=np.float64) - np.asarray(measured, dtype=np.float64)
    if e.size == 0:
        return {"rmse": float("nan"), "mae": float("nan"), "max": float("nan"),
                "nrmse": float("nan"), "fit_percent": float("nan"), "samples": 0}
    rmse = float(np.sqrt(np.mean(e**2)))
    span = float(np.ptp(measured))
    dev = float(np.linalg.norm(measured - np.mean(measured)))
    return {"rmse": rmse, "mae": float(np.mean(np.abs(e))), "max": float(np.max(np.abs(e))),
            "nrmse": rmse / span if span > 0 else float("inf"),
            "fit_percent": 100.0 * (1.0 - float(np.linalg.norm(e)) / dev) if dev > 0 else float("nan"),
            "samples": int(e.size)}


FINAL_S = 0.05  # ``final_error`` averages the last 50 ms, so one noisy sample does not decide it


def _final(e: np.ndarray, rate_hz: float) -> float:
    n = max(1, round(FINAL_S * rate_hz))
    return float(np.mean(e[-n:])) if e.size else float("nan")


def tracking(reference: np.ndarray, measured: np.ndarray, rate_hz: float) -> dict[str, float]:
    """Tracking errors of `003_…` eq. 1, e = r − y, in the displacement unit.

    ``iae`` = Σ|e|·Δt (unit·s), ``mean_iae`` = IAE/N, ``rrmse`` = 100·sqrt(Σe² / Σr²) %;
    ``final_error`` is the mean signed error over the last ``FINAL_S`` (a positioning
    task's result, as `004_…` reports it).
    The paper prints Σr under the root, which is not scale-free (and undefined for a
    reference through zero); Σr² is the usual relative RMSE and the one used here.
    """
    r = np.asarray(reference, dtype=np.float64)
    e = r - np.asarray(measured, dtype=np.float64)
    if e.size == 0:
        return {k: float("nan") for k in ("mae", "rmse", "max", "iae", "mean_iae", "rrmse",
                                          "final_error")} | {"samples": 0}
    iae = float(np.sum(np.abs(e)) / rate_hz)
    r2 = float(np.sum(r * r))
    return {"mae": float(np.mean(np.abs(e))), "rmse": float(np.sqrt(np.mean(e * e))),
            "max": float(np.max(np.abs(e))), "iae": iae, "mean_iae": iae / e.size,
            "rrmse": 100.0 * float(np.sqrt(np.sum(e * e) / r2)) if r2 > 0 else float("nan"),
            "final_error": _final(e, rate_hz), "samples": int(e.size)}


def reference_at_readings(reference: np.ndarray, latency_periods: float) -> np.ndarray:
    """r(t_k − L) for every sample k of ``reference`` (shape (n,) [um]): the reference
    linearly interpolated ``latency_periods`` = L/T samples back, held at its first value
    before the record starts. L = 0 returns ``reference`` itself."""
    r = np.asarray(reference, dtype=np.float64)
    if not latency_periods > 0 or r.size == 0:
        return r
    k = np.arange(r.size, dtype=np.float64)
    return np.interp(k - latency_periods, k, r, left=r[0])


class ReadingInstants:
    """`reference_at_readings` over a stream of consecutive blocks: keeps the last
    ⌈L⌉ + 1 reference samples of each block for the next."""

    def __init__(self, latency_periods: float):
        self.latency = max(0.0, float(latency_periods))
        self.keep = int(math.ceil(self.latency)) + 1
        self.tail: np.ndarray | None = None

    def __call__(self, reference: np.ndarray) -> np.ndarray:
        r = np.asarray(reference, dtype=np.float64)
        if not self.latency > 0 or r.size == 0:
            return r
        if self.tail is None:
            self.tail = np.full(self.keep, r[0])
        ext = np.concatenate([self.tail, r])
        self.tail = ext[-self.keep:]
        return reference_at_readings(ext, self.latency)[self.keep:]


class TrackingAccumulator:
    """`tracking` over a stream of blocks in constant memory (a trial of any length), plus
    percentiles of the controller's step time from a log-spaced histogram (0.1 µs … 10 s)."""

    EDGES = np.logspace(-1, 7, 801)

    def __init__(self, rate_hz: float):
        self.rate_hz = rate_hz
        self.n = 0
        self.abs = self.sq = self.r2 = 0.0
        self.max = 0.0
        self.true = None
        self.hist = np.zeros(self.EDGES.size + 1, dtype=np.int64)
        self.tail = np.empty(0)  # the last FINAL_S of errors

    def add(self, reference, measured, true=None, compute_us=None, *, aimed=None) -> None:
        """One block: ``reference`` r(t_k), the ``measured`` readings, the ``true`` position
        (scored against r(t_k)) and, for a reading with latency, ``aimed`` = r(t_k − L)
        (`ReadingInstants`) that the readings are scored against."""
        r = np.asarray(reference, dtype=np.float64)
        ok = np.isfinite(r)
        r = r[ok]
        if not r.size:
            return
        a = r if aimed is None else np.asarray(aimed, dtype=np.float64)[ok]
        e = a - np.asarray(measured, dtype=np.float64)[ok]
        self.n += e.size
        self.abs += float(np.sum(np.abs(e)))
        self.sq += float(np.sum(e * e))
        self.r2 += float(np.sum(a * a))
        self.max = max(self.max, float(np.max(np.abs(e))))
        self.tail = np.concatenate([self.tail, e])[-max(1, round(FINAL_S * self.rate_hz)):]
        if true is not None:
            if self.true is None:
                self.true = TrackingAccumulator(self.rate_hz)
            self.true.add(r, np.asarray(true)[ok])
        if compute_us is not None:
            idx = np.searchsorted(self.EDGES, np.asarray(compute_us)[ok])
            self.hist += np.bincount(idx, minlength=self.hist.size)

    def result(self) -> dict[str, float]:
        if not self.n:
            return tracking(np.empty(0), np.empty(0), self.rate_hz)
        iae = self.abs / self.rate_hz
        return {"mae": self.abs / self.n, "rmse": float(np.sqrt(self.sq / self.n)),
                "max": self.max, "iae": iae, "mean_iae": iae / self.n,
                "rrmse": 100.0 * float(np.sqrt(self.sq / self.r2)) if self.r2 > 0
                else float("nan"), "final_error": _final(self.tail, self.rate_hz),
                "samples": self.n}

    def percentile(self, q: float) -> float:
        """Upper edge of the histogram bin holding the q-th percentile [µs]."""
        total = int(self.hist.sum())
        if not total:
            return float("nan")
        i = int(np.searchsorted(np.cumsum(self.hist), q / 100 * total))
        return float(self.EDGES[min(i, self.EDGES.size - 1)])
