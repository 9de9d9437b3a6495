"""Step budgets of the other papers' controllers (p99 ≤ 50 µs each), each against a
torch-in-the-loop implementation of the same step in this process:

- ``nmpc-multistep`` (`000_…`): EKF fusion + Algorithm 1's LM iterations (the default cap) on
  the multi-step network, in a closed loop on `selfsensing250`; the baseline evaluates the
  network and its Jacobian with torch (autograd) for one LM iteration and does the LM step and
  the EKF in Python.
- ``iftsmc`` (`003_…`): GRU inference (32 units, stepped 10× per 1 kHz period as at the
  paper's 10 kHz identification rate) + the sliding-mode law, on `pk4fyc2`; the baseline
  runs the same GRU sub-steps through ``torch.nn.GRU``.
"""

from __future__ import annotations

import math
import time

import numpy as np
import torch

from workbench.control.base import Limits
from workbench.control.iftsmc import IftsmcConfig, IftsmcController
from workbench.control.multistep import MultistepConfig, MultistepNmpc
from workbench.excitation import Range, make_excitation, prepare
from workbench.models.gru import GruConfig, GruModel, GruScales
from workbench.training.torch_models import TorchGru, gru_from_torch, gru_to_torch
from workbench.models.lagged import multistep_config
from workbench.composition import make_plant
from workbench.training.lagged_fit import LaggedFitConfig, fit_lagged
from workbench.training.records import Records

STEPS = 3000


def _loop(plant, ctl, ref) -> np.ndarray:
    rest = plant.reset(1)
    ctl.reset(measurement=rest.displacement_um, command=rest.command_v)
    y, times = rest.displacement_um, []
    for k in range(STEPS):
        t0 = time.perf_counter()
        u = ctl.step(reference=ref[k:k + 2], measurement=y)
        times.append(time.perf_counter() - t0)
        y = plant.step(u).displacement_um
    return np.array(times[300:]) * 1e6


def _multistep_model():
    plant = make_plant("selfsensing250")
    e = prepare(make_excitation("multisine", band_hz=(0.2, 20.0)), limits=Range(0, 60),
                rate_hz=250, duration_s=40, seed=1, plant="selfsensing250")
    plant.reset(1)
    b = plant.simulate(e.render(rate_hz=250, duration_s=40, seed=1))
    rec = Records([b["command"]], [b["displacement"]], 250.0, [True])
    model, _ = fit_lagged(multistep_config(na=3, nb=2, horizon=3), LaggedFitConfig(lm_iter=40),
                          rec, rec)
    return model


def _torch_multistep_step(ctl: MultistepNmpc, R: np.ndarray) -> None:
    """One LM iteration with the network and its Jacobian in torch, the rest in Python."""
    (W1, b1, W2, b2, t_std, mean, std, lags, is_y, pos, neg, absolute, static,
     equilibrium) = (torch.as_tensor(v) if isinstance(v, np.ndarray) else v for v in ctl.net)
    yh, uh = torch.as_tensor(ctl.yh), torch.as_tensor(ctl.uh)

    def net(x):
        return torch.tanh(W1 @ x + b1) @ W2.T

    def f(U):
        raw = torch.stack([yh[lag] if y else (uh[lag] if lag >= 0 else U[-1 - lag])
                           for lag, y in zip(lags.tolist(), is_y.tolist())])
        v = raw[pos] - torch.where(neg >= 0, raw[neg.clamp(min=0)], torch.zeros(()))
        v = torch.where(absolute, v.abs(), v)
        x = (v - mean) / std
        out = net(x) - net(torch.where(static, x, -mean / std)) if equilibrium else net(x) + b2
        return yh[0] + out * t_std

    U = torch.as_tensor(ctl.U.copy())
    first = ctl.first
    fU = f(U)[first:]
    J = torch.autograd.functional.jacobian(lambda u: f(u)[first:], U).numpy()
    h = np.concatenate([fU.detach().numpy() - R, math.sqrt(ctl.config.b) *
                        np.diff(np.concatenate([[ctl.uh[0]], ctl.U]))])
    D = np.eye(U.numel()) - np.eye(U.numel(), k=-1)
    G = np.vstack([J, math.sqrt(ctl.config.b) * D])
    A = G.T @ G
    step = -np.linalg.solve(A + 1e-3 * np.max(np.diag(A)) * np.eye(U.numel()), G.T @ h)
    f(U + torch.as_tensor(step))
    ctl._fuse(float(ctl.yh[0]))


def multistep_step() -> list[dict]:
    model = _multistep_model()
    plant = make_plant("selfsensing250")
    ctl = MultistepNmpc(model, Limits.of(plant.info), MultistepConfig(noise_um=0.003))
    t = np.arange(1, STEPS + 3) / 250
    ref = 4 * np.sin(2 * np.pi * 1 * t - np.pi / 2) + 5
    us = _loop(plant, ctl, ref)
    p50, p99 = float(np.percentile(us, 50)), float(np.percentile(us, 99))
    torch.set_num_threads(1)
    R = ref[:ctl.nU]
    for _ in range(20):  # warm torch up
        _torch_multistep_step(ctl, R)
    t0 = time.perf_counter()
    for _ in range(300):
        _torch_multistep_step(ctl, R)
    torch_us = (time.perf_counter() - t0) / 300 * 1e6
    return [{"name": f"nmpc-multistep step p99 (≤ {ctl.config.max_iter} LM it, EKF)", "value": p99, "unit": "us",
             "budget": "<= 50 us", "ok": p99 <= 50, "ratio": torch_us / p99,
             "baseline": f"p50 {p50:.1f} us; torch in the loop {torch_us:.0f} us"}]


def _gru_model(hidden: int = 32) -> GruModel:
    torch.manual_seed(0)
    net = TorchGru(hidden)
    scales = GruScales(x_mean=19.0, x_std=10.0, dx_std=0.01, y_mean=70.0, y_std=40.0)
    model = gru_from_torch(GruConfig(hidden=hidden, inverse=True), scales, 10_000.0,
                                net.double())
    model.second_order = {"m_over_d": 0.0, "b_over_d": 0.08, "k_over_d": 3.9}
    return model


def iftsmc_step() -> list[dict]:
    model = _gru_model()
    plant = make_plant("pk4fyc2", rate_hz=1000)
    config = IftsmcConfig(alpha=40.0, lam=4000.0, K=90.0, beta=1e-3, tune=False)
    ctl = IftsmcController(model, Limits.of(plant.info), 1000.0, config)
    t = np.arange(1, STEPS + 3) / 1000
    ref = 17 * np.sin(2 * np.pi * t - np.pi / 2) + 19
    us = _loop(plant, ctl, ref)
    p50, p99 = float(np.percentile(us, 50)), float(np.percentile(us, 99))
    torch.set_num_threads(1)
    net = gru_to_torch(model)
    h = torch.zeros(1, 1, 32, dtype=torch.float64)
    x = torch.zeros(1, 10, 3, dtype=torch.float64)
    with torch.no_grad():
        for _ in range(50):
            net.gru(x, h)
        t0 = time.perf_counter()
        for k in range(1000):
            z, h = net.gru(x, h)
            u = float(net.fc(z[:, -1]).item())
            s = 0.01 + config.alpha * 0.001
            u += -config.K * math.tanh(config.beta * s) + 3.9 * 0.001
        torch_us = (time.perf_counter() - t0) / 1000 * 1e6
    return [{"name": "iftsmc step p99 (GRU 32, 10 sub-steps)", "value": p99, "unit": "us",
             "budget": "<= 50 us", "ok": p99 <= 50, "ratio": torch_us / p99,
             "baseline": f"p50 {p50:.1f} us; torch.nn.GRU in the loop {torch_us:.0f} us"}]


BENCHMARKS = [multistep_step, iftsmc_step]
