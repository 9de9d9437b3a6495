"""Control budgets: the NMPC-LM step with the paper's settings (N1 = 1, N2 = 7, ρ = 50,
≤ 5 iterations) p99 ≤ 50 µs, against a straightforward torch-autograd implementation of the
same step (the Hessian by autograd); the PID step ≤ 2 µs; offline replay with the NMPC
≥ 20 k steps/s end to end (loop, plant, log, metrics), against the bare controller loop."""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
import torch

from bench_identification import _records
from workbench.composition.controllers import sensor_noise_um
from workbench.control.base import Limits
from workbench.control.nmpc import NmpcConfig, NmpcController
from workbench.control.pid import PidConfig, PidController
from workbench.models.narmax import NarmaxConfig
from workbench.training.narmax_fit import NarmaxFitConfig, fit_narmax


def _model(hidden: int):
    train, val = _records(30_000, 1), _records(10_000, 2)
    fit = NarmaxFitConfig(windows=(200,), max_iter=20)
    model, _ = fit_narmax(NarmaxConfig(hidden=hidden), fit, train, val)
    return model


def _torch_step(model, st, R, U0, rho, max_iter):
    """The same Algorithm 2, written the obvious way: torch forward over the horizon,
    gradient and Hessian by autograd."""
    s = st.s
    theta = torch.as_tensor(model.theta)
    H, D, na = st.H, st.D, st.na
    W1 = theta[:H * D].reshape(H, D)
    b1, W2, b2 = theta[H * D:H * D + H], theta[H * D + H:H * D + 2 * H], theta[H * D + 2 * H]
    A = torch.as_tensor(st.A)
    ca, c = torch.as_tensor(st.ca), torch.as_tensor(st.creep)
    up = torch.as_tensor(st.upast)
    Rt = torch.as_tensor(R)

    def net(x):
        return torch.tanh(W1 @ x + b1) @ W2 + b2

    def J(U):
        hist, z = torch.as_tensor(st.hist), torch.as_tensor(st.z)
        u_seq = torch.cat([up.flip(0), up[0] + torch.cumsum(U, 0)])
        un = (u_seq - s.u_mean) / s.u_std
        du = (u_seq[1:] - u_seq[:-1]) / s.du_std
        P = up.numel()
        cost = rho * torch.sum((U / s.u_std) ** 2)
        for j in range(R.size):
            k = P + j
            exo = torch.stack([un[k], du[k - 1], du[k - 2], du[k - 1].abs(), du[k - 2].abs()])
            x = torch.cat([A @ hist, exo])
            rest = torch.zeros_like(x)
            rest[0], rest[na] = x[0], x[na]
            ync = st.skip * hist[0] + st.oscale * (net(x) - net(rest))
            z = ca * z + (1 - ca) * ync
            cost = cost + (Rt[j] - (ync + z @ c)) ** 2
            hist = torch.cat([ync.reshape(1), hist[:-1]])
        return cost

    U = torch.as_tensor(U0).clone()
    lam = 1e-3
    for _ in range(max_iter):
        Ur = U.clone().requires_grad_(True)
        j0 = J(Ur)
        G = torch.autograd.grad(j0, Ur)[0]
        Hm = torch.autograd.functional.hessian(J, U)
        while True:
            try:
                L = torch.linalg.cholesky(Hm + lam * torch.eye(U.numel(), dtype=U.dtype))
                break
            except RuntimeError:
                lam *= 4
        mu = torch.cholesky_solve(-G[:, None], L)[:, 0]
        with torch.no_grad():
            jt = J(U + mu)
        ratio = 2 * (j0 - jt) / (lam * mu @ mu - mu @ G)
        lam = lam * 2 if ratio < 0.25 else lam / 2 if ratio > 0.75 else lam
        if jt < j0:
            U = U + mu
    return U


def nmpc_step(hidden: int = 5) -> list[dict]:
    """With the paper's q = 5 hidden neurons (`001_…` §II); the workbench's default model has
    10, which costs about 1.6× per step."""
    from workbench.composition import make_plant

    model = _model(hidden)
    plant = make_plant("p753")
    limits = Limits.of(plant.info)
    # the filtered state, as a trial on p753 runs it
    config = NmpcConfig(rho=50.0, noise_um=sensor_noise_um(plant.info))
    ctl = NmpcController(model, limits, config)
    rest = plant.reset(3)
    ctl.reset(measurement=rest.displacement_um, command=rest.command_v)
    t = np.arange(1, 5001) / 1e4
    ref = 4 * np.sin(2 * np.pi * 10 * t - np.pi / 2) + 4 + rest.displacement_um
    ref = np.concatenate([ref, np.full(8, ref[-1])])
    y, times = rest.displacement_um, []
    for k in range(5000):
        t0 = time.perf_counter()
        u = ctl.step(reference=ref[k:k + 7], measurement=y)
        times.append(time.perf_counter() - t0)
        y = plant.step(u).displacement_um
    us = np.array(times[500:]) * 1e6
    p50, p99 = float(np.percentile(us, 50)), float(np.percentile(us, 99))
    st = ctl.state
    R = (ref[5000 - 7:5000] - st.s.y_mean) / st.s.y_std
    torch.set_num_threads(1)
    t0 = time.perf_counter()
    for _ in range(5):
        _torch_step(model, st, R, np.zeros(7), 50.0, 5)
    torch_us = (time.perf_counter() - t0) / 5 * 1e6
    pid = PidController(PidConfig(kp=1.0, ki=1e4), limits, 1e4)
    pid.reset(measurement=0.0, command=0.0)
    t0 = time.perf_counter()
    for k in range(100_000):
        pid.step(reference=ref[k % 5000:k % 5000 + 1], measurement=0.0)
    pid_us = (time.perf_counter() - t0) / 100_000 * 1e6
    return [
        {"name": f"NMPC-LM step p99 (q={hidden}, N2=7, rho=50)", "value": p99, "unit": "us",
         "budget": "<= 50 us", "ok": p99 <= 50, "ratio": torch_us / p99,
         "baseline": f"p50 {p50:.1f} us; torch autograd step {torch_us / 1e3:.1f} ms"},
        {"name": "PID step", "value": pid_us, "unit": "us", "budget": "<= 2 us",
         "ok": pid_us <= 2, "ratio": p50 / pid_us, "baseline": f"NMPC p50 {p50:.1f} us"},
    ]


def _replay_rate(source, model, options: dict, tmp) -> float:
    from pathlib import Path

    from workbench.models import artifacts
    from workbench.replaying import run_replay

    folder = artifacts.save(model, Path(tmp) / "model", dataset={"id": "bench", "ranges": {}},
                            report={}, force=True)
    rates = []
    for i in range(3):
        summary = run_replay(source, controller="nmpc", out=Path(tmp) / f"r{i}.mcap",
                             model=folder, options=dict(options), force=True)
        rates.append(summary.samples / summary.elapsed_s)
    return float(np.median(rates))


def _bare_rate(model, config: NmpcConfig) -> float:
    from workbench.composition import make_plant

    plant = make_plant("p753")
    config = replace(config, noise_um=sensor_noise_um(plant.info))  # as the replay runs it
    ctl = NmpcController(model, Limits.of(plant.info), config)
    rest = plant.reset(1)
    ctl.reset(measurement=rest.displacement_um, command=rest.command_v)
    ref = rest.displacement_um + 4 * np.sin(2 * np.pi * 10 * np.arange(10_008) / 1e4) + 4
    y = rest.displacement_um
    t0 = time.perf_counter()
    for k in range(10_000):
        y = plant.step(ctl.step(reference=ref[k:k + 7], measurement=y)).displacement_um
    return 10_000 / (time.perf_counter() - t0)


def replay_throughput() -> list[dict]:
    """`workbench replay` of a 1 s, 10 kHz PID trial through the NMPC: steps per second of the
    logged loop (`TrialSummary.elapsed_s`, which leaves out loading the model), against the
    same controller and plant stepped bare. With the paper's settings (q = 5, ρ = 50) and with
    the workbench's defaults (10 neurons, ρ = 0.05)."""
    import tempfile
    from pathlib import Path

    from workbench.composition.plants import PlantSpec
    from workbench.composition.request import TrialRequest
    from workbench.references import ReferenceSpec
    from workbench.trials import run_trial

    spec = ReferenceSpec.parse("sine", {"frequency_hz": 10.0, "amplitude": 4.0,
                                        "offset": 4.0})  # a reference: in µm
    results = []
    with tempfile.TemporaryDirectory(dir=Path.cwd()) as tmp:
        source = Path(tmp) / "pid.mcap"
        run_trial(TrialRequest(plant=PlantSpec("p753", {}, 1e4), controller="pid", out=source,
                               reference=spec, duration_s=1.0, seed=1,
                               options={"kp": 1.0, "ki": 1e4}))
        for what, hidden, rho in (("paper: q = 5, rho = 50", 5, 50.0),
                                  ("default: 10 neurons", 10, None)):
            model = _model(hidden)
            options = {} if rho is None else {"rho": rho}
            replay = _replay_rate(source, model, options, tmp)
            bare = _bare_rate(model, NmpcConfig(**options))
            results.append({"name": f"replay with NMPC ({what})", "value": replay / 1e3,
                            "unit": "k/s", "budget": ">= 20 k/s", "ok": replay >= 20e3,
                            "ratio": replay / bare,
                            "baseline": f"controller + plant bare {bare / 1e3:.1f} k/s"})
    return results


BENCHMARKS = [nmpc_step, replay_throughput]
