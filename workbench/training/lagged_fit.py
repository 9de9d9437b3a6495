"""Fit the lag-window MLPs (multi-step NARMAX, MFNN2) with Adam and the L2 penalty of
`000_…` eq. 6, on mini-batches of rows, stopping early on the validation rows."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from workbench.datasets import lagged
from workbench.errors import ConfigError
from workbench.models.lagged import LaggedConfig, LaggedModel
from workbench.training.torch_models import TorchMLP
from workbench.training.adam import AdamConfig, train_adam
from workbench.training.records import Records


@dataclass(frozen=True)
class LaggedFitConfig:
    batch: int = 1024
    adam: AdamConfig = AdamConfig(lr=3e-3, l2=1e-6, max_iter=6000, eval_every=200, patience=6)


def _raw(config: LaggedConfig, records: Records) -> np.ndarray:
    terms = list(config.targets) + [config.base] + list(config.terms)
    rows = [lagged({"command": u, "displacement": y}, terms)
            for u, y in zip(records.inputs, records.outputs)]
    rows = [r for r in rows if r.size]
    if not rows:
        raise ConfigError(f"{config.kind}: no segment is long enough for these lags")
    return np.concatenate(rows)


def fit_lagged(config: LaggedConfig, fit: LaggedFitConfig, train: Records, val: Records, *,
               progress=None) -> tuple[LaggedModel, dict]:
    nt = len(config.targets)
    raw = _raw(config, train)
    inc = raw[:, :nt] - raw[:, nt:nt + 1]
    X = raw[:, nt + 1:]
    x_mean, x_std = X.mean(axis=0), X.std(axis=0)
    x_std[x_std == 0] = 1.0
    t_std = inc.std(axis=0)
    t_std[t_std == 0] = 1.0
    Xt = torch.as_tensor((X - x_mean) / x_std, dtype=torch.float32)
    Tt = torch.as_tensor(inc / t_std, dtype=torch.float32)
    if val:
        vr = _raw(config, val)
        Xv = torch.as_tensor((vr[:, nt + 1:] - x_mean) / x_std, dtype=torch.float32)
        Tv = torch.as_tensor((vr[:, :nt] - vr[:, nt:nt + 1]) / t_std, dtype=torch.float32)
    else:
        Xv, Tv = Xt[-10_000:], Tt[-10_000:]
    torch.manual_seed(fit.adam.seed)
    net = TorchMLP(X.shape[1], config.hidden, nt)

    def batch_loss(gen):
        idx = torch.randint(0, Xt.shape[0], (fit.batch,), generator=gen)
        return ((net(Xt[idx]) - Tt[idx]) ** 2).mean()

    def validate():
        with torch.no_grad():
            return float(((net(Xv) - Tv) ** 2).mean().sqrt())

    report = train_adam(net, batch_loss, validate, fit.adam, progress=progress)
    net = net.double()
    model = LaggedModel(config, x_mean, x_std, t_std,
                        net.hidden.weight.detach().numpy().copy(),
                        net.hidden.bias.detach().numpy().copy(),
                        net.out.weight.detach().numpy().copy(),
                        net.out.bias.detach().numpy().copy(), train.rate_hz)
    report["val_rmse_normalised"] = report["best_val"]
    return model, report
