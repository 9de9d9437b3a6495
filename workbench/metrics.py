"""Figures of merit computed the same way everywhere (tests, tools, reports)."""

from __future__ import annotations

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
