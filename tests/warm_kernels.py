"""Compile the costliest numba kernels once, before the suite's workers start.

On a clean clone numba's cache is empty, and both xdist workers compiled the same kernels in
their first tests at the same time. `nmpc_kernels.control_step` alone takes ≈ 27 s of CPU (with
`predict` and `solve`), `narmax_kernels.simulate` ≈ 10 s, the plants' kernels 3–6 s each.
`tests/conftest.py` runs the two groups below in two processes, one per core, so that each
kernel is compiled once; with a warm cache each group only loads them (≈ 2 s). Exercised on
models built from their defaults, not trained: compiling depends on the argument types alone.

    python tests/warm_kernels.py GROUP   (GROUP: control | models)
"""

from __future__ import annotations

import sys

import numpy as np


def _narmax():
    from workbench.models.features import Scales
    from workbench.models.narmax import NarmaxConfig, NarmaxModel, initial_theta

    config = NarmaxConfig()
    return NarmaxModel(config, Scales(60.0, 30.0, 0.5, 7.0, 3.5, 0.05), 10_000.0,
                       initial_theta(config, seed=1))


def control() -> None:
    """The NMPC's period (with the stage aim and the filtered state), DL-MPC, the p753 plant."""
    from workbench.composition import make_plant
    from workbench.control.base import Limits
    from workbench.control.dlmpc import DlmpcController
    from workbench.control.nmpc import NmpcConfig, NmpcController

    model, limits = _narmax(), Limits(0.0, 120.0, 1.0)
    plant = make_plant("p753")
    rest = plant.reset(1)
    for ctl in (NmpcController(model, limits, NmpcConfig(noise_um=5e-4), latency_periods=0.16),
                DlmpcController(model, limits, latency_periods=0.16)):
        ctl.reset(measurement=rest.displacement_um, command=rest.command_v)
        y = rest.displacement_um
        for _ in range(3):
            u = ctl.step(reference=np.full(64, 1.0), measurement=y)
            y = plant.step(limits.clamp(u, rest.command_v)).displacement_um


def models() -> None:
    """NARMAX and multi-step free runs, the multi-step NMPC, the stick–slip plant, the
    Bouc–Wen integrator and the robust tuner's ensemble IAE."""
    from workbench.composition import make_plant
    from workbench.control.base import Limits
    from workbench.control.multistep import MultistepConfig, MultistepNmpc
    from workbench.models.lagged import LaggedModel, multistep_config

    u = np.linspace(10.0, 50.0, 400)
    _narmax().simulate(u, y_init=np.full(8, 3.0))
    config = multistep_config(na=3, nb=2, horizon=3, nk=1)
    width, hidden, outputs = config.feature_map().width, config.hidden, len(config.targets)
    rng = np.random.default_rng(1)
    lagged = LaggedModel(config, np.zeros(width), np.ones(width), np.ones(outputs),
                         0.1 * rng.standard_normal((hidden, width)), np.zeros(hidden),
                         0.1 * rng.standard_normal((outputs, hidden)), np.zeros(outputs), 250.0)
    ctl = MultistepNmpc(lagged, Limits(0.0, 60.0, 1.0), MultistepConfig())
    ctl.reset(measurement=5.0, command=20.0)
    for _ in range(3):
        ctl.step(reference=np.array([5.1, 5.2]), measurement=5.0)
    lagged.simulate(np.full(50, 20.0), y_init=np.full(config.span + 1, 5.0))
    stage = make_plant("passd")
    stage.reset(1)
    stage.simulate(np.full(20, 10.0))
    from workbench import boucwen
    from workbench.tuning import ensemble

    boucwen.simulate(np.zeros((8 + 16) * boucwen.UPSAMPLE), keep=8)
    ensemble._pid_arx_iae(np.array([0.5]), np.array([0.1, 0.05]), 1.0, 10.0, 0.0, 10.0, 1e-3,
                          np.linspace(0.0, 1.0, 50), np.zeros(50), 10)


if __name__ == "__main__":
    {"control": control, "models": models}[sys.argv[1]]()
