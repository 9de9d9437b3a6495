"""Re-derive the presets' "calibrated" numbers (`workbench/plants/presets.py`).

For each preset: the Bouc–Wen α giving the target loop width of a 1 Hz full-range sine
(the width does not depend on the static gain d, since h scales with α·d), then d for the
target travel. Prints the values to paste into presets.py; the physics tests check them.

    .venv/bin/python tools/calibrate_presets.py
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.optimize import brentq

from workbench.metrics import hysteresis_loop
from workbench.plants import PRESETS, simulator_for
from workbench.plants.params import StickSlipParams

TARGETS = {"p753": (15.0, 0.12), "pk4fyc2": (38.5, 0.14), "selfsensing250": (12.0, 0.12),
           "passd": (12.0, 0.12)}  # (travel [um], loop width)
RATE = 10_000.0


def loop(pea) -> tuple[float, float]:
    plant = simulator_for(dataclasses.replace(pea, sensor=dataclasses.replace(
        pea.sensor, noise_nm_rms=0.0)), name="calibration", rate_hz=RATE)
    lo, hi = pea.amplifier.command_min_v, pea.amplifier.command_max_v
    t = np.arange(3 * int(RATE)) / RATE
    b = plant.simulate((lo + hi) / 2 + (hi - lo) / 2 * np.sin(2 * np.pi * t - np.pi / 2))
    n = int(RATE)
    return hysteresis_loop(b["piezo_voltage"][-n:], b["true_displacement"][-n:])


def calibrate(pea, travel: float, width: float):
    def with_alpha(a):
        return dataclasses.replace(pea, hysteresis=dataclasses.replace(pea.hysteresis, alpha=a))

    alpha = brentq(lambda a: loop(with_alpha(a))[1] - width, 0.01, 2.0, xtol=1e-5)
    pea = with_alpha(alpha)
    d = pea.mechanics.gain_um_per_v * travel / loop(pea)[0]
    return alpha, d


def main() -> None:
    for name, (travel, width) in TARGETS.items():
        params = PRESETS[name].params
        pea = params.pea if isinstance(params, StickSlipParams) else params
        alpha, d = calibrate(pea, travel, width)
        print(f"{name:<15} alpha={alpha:.4f}  gain_um_per_v={d:.5f}   "
              f"(now {pea.hysteresis.alpha:.4f}, {pea.mechanics.gain_um_per_v:.5f})")


if __name__ == "__main__":
    main()
