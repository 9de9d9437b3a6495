"""Aim the stage, not the reading: the reference a late reading should equal.

A reading that arrives at t_k measured the stage at t_k − L, L the plant's reading latency
(`PlantInfo.latency_s`, or the input delay a model identified). A controller that makes the
reading y(k) equal r(t_k) therefore puts the stage L ahead of the reference: on `p753`
(L = 15.9 µs, its sensor's 10 kHz low-pass) a 10 Hz, 4 µm sine's motion over L is 2.8 nm
RMS, five times the NMPC's measured error. `StageAim` turns the loop's preview
r(k), r(k+1), … into the values at the instants the coming readings measure,
r(t_{k+j} − L), by linear interpolation between the reference's samples; the measured error
of `workbench.metrics` compares each reading with the same value. With L = 0 it hands the
preview through unchanged (bit for bit).
"""

from __future__ import annotations

import math

import numba
import numpy as np


class StageAim:
    """The preview shifted back by ``latency_periods`` = L / T (control periods, ≥ 0).

    With L = m + f (m whole periods, 0 ≤ f < 1), r(k + j − L) = (1 − f) r(k + j − m) +
    f r(k + j − m − 1); the m + 1 reference samples before the preview are kept from earlier
    steps (the rest position before the first).

    Parameters
    ----------
    latency_periods : float
        The reading's latency in control periods.
    """

    def __init__(self, latency_periods: float):
        if not (math.isfinite(latency_periods) and latency_periods >= 0):
            raise ValueError(f"a reading latency is ≥ 0 periods, got {latency_periods}")
        self.latency = float(latency_periods)
        self.m = int(math.floor(self.latency))
        self.f = self.latency - self.m
        self.active = self.latency > 0.0
        self.past = np.zeros(self.m + 1)  # r(k−m−1) … r(k−1)

    def reset(self, rest: float) -> None:
        """Before the first step: every earlier reference is the rest position [um]."""
        self.past[:] = rest

    def first(self, r0: float) -> float:
        """r(t_k − L) alone, from r(k) = ``r0`` (a PID's one value; the same arithmetic as
        `shift` without the arrays); call once per period instead of `shift`."""
        past, m, f = self.past, self.m, self.f
        later = past[1] if m else r0
        out = (1.0 - f) * later + f * past[0]
        if m:
            past[:-1] = past[1:]
        past[-1] = r0
        return float(out)

    def shift(self, reference: np.ndarray) -> np.ndarray:
        """r(t_{k+j} − L) for j < len(reference) [um], from the preview r(k …); call once
        per period (it remembers r(k) for the next)."""
        if not self.active:
            return reference
        if len(reference) < 1:  # the kernel would read r(k) past the end
            raise ValueError("a reference preview has at least one sample, r(k)")
        out = np.empty(len(reference))
        shift_preview(np.asarray(reference, dtype=np.float64), self.past, self.f, out)
        return out


@numba.njit(cache=True)
def shift_preview(reference, past, f, out):
    """``out[j]`` ← r(t_{k+j} − L) = (1 − f) ext[j+1] + f ext[j] for j < out.size, with ext =
    ``past`` ++ ``reference`` (``past`` the m + 1 samples before the preview, r(k−m−1) …
    r(k−1)); then ``past`` ← ext[1 : m + 2], one period on. Needs reference.size ≥ out.size ≥ 1.
    A kernel because the NMPC calls it inside its own period (`nmpc_kernels.control_step`),
    where a Python call and its lists would cost more than the arithmetic."""
    m1 = past.size
    g = 1.0 - f
    for j in range(out.size):
        a = past[j + 1] if j + 1 < m1 else reference[j + 1 - m1]
        b = past[j] if j < m1 else reference[j - m1]
        out[j] = g * a + f * b
    for i in range(m1):
        past[i] = past[i + 1] if i + 1 < m1 else reference[i + 1 - m1]


def latency_periods(latency_s: float | None, rate_hz: float) -> float:
    """A latency in control periods, never negative.

    Parameters
    ----------
    latency_s : float or None
        The reading's latency [s]; None when none is known (taken as 0).
    rate_hz : float
        Control rate [Hz].
    """
    return max(0.0, float(latency_s or 0.0) * rate_hz)
