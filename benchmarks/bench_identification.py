"""Identification budgets: LM training of a 5-neuron NARMAX on 100 k samples (<= 30 s), GRU
training on 100 k samples to its early-stopping point (<= 5 min), the state-space family's
training on the Bouc-Wen benchmark (<= 10 min), and fast free-run inference (>= 1 M steps/s)
against stepping the torch model."""

from __future__ import annotations

import time

import numpy as np
import torch

from workbench.excitation import Range, make_excitation, prepare
from workbench.models.gru import GruConfig
from workbench.models.narmax import NarmaxConfig
from workbench.training.torch_models import TorchNarmax
from workbench.composition import make_plant
from workbench.training.gru_fit import GruFitConfig, fit_gru
from workbench.training.narmax_fit import NarmaxFitConfig, fit_narmax
from workbench.training.records import Records


def _records(n: int, seed: int) -> Records:
    plant = make_plant("p753")
    e = prepare(make_excitation("multisine", band_hz=(1.0, 200.0)), limits=Range(-20, 120),
                rate_hz=1e4, duration_s=n / 1e4, seed=seed, plant="p753")
    plant.reset(seed)
    b = plant.simulate(e.render(rate_hz=1e4, duration_s=n / 1e4, seed=seed))
    return Records([b["command"]], [b["displacement"]], 1e4, [False])


def narmax_lm() -> list[dict]:
    train, val = _records(100_000, 1), _records(20_000, 2)
    t0 = time.perf_counter()
    model, report = fit_narmax(NarmaxConfig(hidden=5), NarmaxFitConfig(windows=()), train, val)
    one_step = time.perf_counter() - t0
    t0 = time.perf_counter()
    fit_narmax(NarmaxConfig(hidden=5), NarmaxFitConfig(), train, val)
    full = time.perf_counter() - t0
    u, y = train.inputs[0], train.outputs[0]
    model.simulate(u[:1000], y_init=y)
    t0 = time.perf_counter()
    model.simulate(u, y_init=y)
    fast = u.size / (time.perf_counter() - t0)
    net = TorchNarmax(model)
    s, na, m = model.scales, model.config.na, 2000
    X = torch.as_tensor(model.lags.exogenous(u[:m], s))[None, na:]
    hist = torch.as_tensor(((y[:na] - s.y_mean) / s.y_std)[::-1].copy())[None]
    z = torch.zeros(1, len(model.config.creep_taus_s), dtype=torch.float64)
    t0 = time.perf_counter()
    with torch.no_grad():
        net(X, hist, z)
    slow = (m - na) / (time.perf_counter() - t0)
    return [
        {"name": "LM NARMAX (5 neurons, 100 k, one-step)", "value": one_step, "unit": "s",
         "budget": "<= 30", "ok": one_step <= 30,
         "baseline": f"with simulation stages {full:.0f} s", "ratio": full / one_step},
        {"name": "NARMAX fast free run", "value": fast / 1e6, "unit": "M steps/s",
         "budget": ">= 1", "ok": fast >= 1e6, "baseline": f"torch stepping {slow / 1e3:.1f} k/s",
         "ratio": fast / slow},
    ]


def gru() -> list[dict]:
    train, val = _records(100_000, 1), _records(20_000, 2)
    t0 = time.perf_counter()
    model, report = fit_gru(GruConfig(), GruFitConfig(), train, val)
    seconds = time.perf_counter() - t0
    return [{"name": "GRU training, 100 k samples", "value": seconds, "unit": "s",
             "budget": "<= 300", "ok": seconds <= 300,
             "baseline": f"{report['reason']} at iteration {report['best_iteration']}",
             "ratio": 1.0}]



def ss() -> list[dict]:
    """The state-space family on the regenerated Bouc–Wen benchmark: training time with the
    defaults and the free-run RMSE it reaches on the multisine test, then the torch-free free run
    against stepping the torch twin one sample at a time (as a controller would)."""
    from workbench import boucwen
    from workbench.models.ss import SsConfig
    from workbench.training.ss_fit import SsFitConfig, TorchSs, fit_ss, validation_rmse

    records = boucwen.generate(0, sweep_samples=1000)
    u, y = records.train[0], records.train[1] * 1e6
    n = u.size * 4 // 5
    train = Records([u[:n]], [y[:n]], 750.0, [True])
    val = Records([u[n:]], [y[n:]], 750.0, [False])
    t0, c0 = time.perf_counter(), time.process_time()
    model, report = fit_ss(SsConfig(), SsFitConfig(), train, val)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    ut, yt = records.test_multisine[0], records.test_multisine[1] * 1e6
    rmse = validation_rmse(model, Records([ut], [yt], 750.0, [True]))
    long_u = np.tile(ut, 125)  # 1 M steps
    model.simulate(long_u[:1000], y_init=yt)
    t0 = time.perf_counter()
    model.simulate(long_u, y_init=yt)
    fast = long_u.size / (time.perf_counter() - t0)
    net = TorchSs(model.config).double()
    sd = {f"{k}.{p}": torch.as_tensor(model.weights[f"{k}.{q}"]) for k in ("enc", "f", "h")
          for p, q in (("inner.weight", "W1"), ("inner.bias", "b1"), ("outer.weight", "W2"),
                       ("outer.bias", "b2"), ("bypass.weight", "L"))}
    net.load_state_dict(sd)
    x = torch.zeros(1, model.config.nx, dtype=torch.float64)
    steps = 2000
    t0 = time.perf_counter()
    with torch.no_grad():
        for k in range(steps):
            net.h(x)
            x = net.f(torch.cat([x, torch.tensor([[float(k % 7)]], dtype=torch.float64)], 1))
    slow = steps / (time.perf_counter() - t0)
    return [
        {"name": "ss training, Bouc-Wen defaults (32 k samples)", "value": wall, "unit": "s",
         "budget": "<= 600", "ok": wall <= 600,
         "baseline": f"CPU {cpu:.0f} s; multisine test RMSE {rmse * 1e-6:.3g} m "
                     f"({report['reason']})", "ratio": cpu / wall},
        {"name": "ss torch-free free run", "value": fast / 1e6, "unit": "M steps/s",
         "budget": ">= 1", "ok": fast >= 1e6, "baseline": f"torch stepping {slow / 1e3:.1f} k/s",
         "ratio": fast / slow},
    ]


BENCHMARKS = (narmax_lm, gru, ss)
