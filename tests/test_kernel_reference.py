"""The numba kernel against a plain-Python replica of the same equations, and against an
adaptive ODE solver of the continuous-time model (the discretisation is exact for the linear
parts and the hysteresis, so the two agree to integration tolerance)."""

import sys

import numpy as np
from conftest import ROOT
from scipy.integrate import solve_ivp

sys.path.insert(0, str(ROOT / "benchmarks"))
from baselines import ReferencePEA, ode_rhs  # noqa: E402

from workbench.composition import make_plant  # noqa: E402
from workbench.plants.presets import P753  # noqa: E402

QUIET = {"noise_nm_rms": 0.0, "lsb_nm": 0.0}


def test_kernel_equals_the_python_replica():
    plant = make_plant("p753", args=QUIET)
    ref = ReferencePEA(plant._P, plant._S)
    u = 50 + 60 * np.sin(np.linspace(0, 20, 3000)) + np.random.default_rng(0).normal(0, 20, 3000)
    block = plant.simulate(u)
    expected = np.array([ref.step(float(c)) for c in u])
    for i, name in enumerate(("command", "displacement", "true_displacement", "piezo_voltage")):
        assert np.allclose(block[name], expected[:, i], rtol=0, atol=1e-12), name


def test_kernel_matches_the_continuous_model():
    rate = 10_000.0
    plant = make_plant("p753", args=QUIET, rate_hz=rate)
    n = 400
    u = 50 + 40 * np.sin(2 * np.pi * 50 * np.arange(n) / rate)
    block = plant.simulate(u)
    applied = block["command"]  # after slew limiting
    rhs, size = ode_rhs(P753, lambda t: applied[min(int(t * rate), n - 1)])
    y0 = np.zeros(size)
    times = (np.arange(n) + 1) / rate
    sol = solve_ivp(rhs, (0, times[-1]), y0, t_eval=times, max_step=1 / rate / 4,
                    rtol=1e-8, atol=1e-10, method="LSODA")
    x = sol.y[size - 3]
    err = np.abs(x - block["true_displacement"])
    assert err.max() < 1e-3 * np.ptp(x)  # within the 20 V command steps of the start
    assert err[50:].max() < 1e-4 * np.ptp(x)
