"""Fit a GRU by simulation error over windows with a burn-in: each window starts from a zero
state, runs ``burn_in`` samples to settle it, and is scored on the rest (the model has no
output feedback, so every training window is a free run)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from workbench.errors import ConfigError
from workbench.models.gru import GruConfig, GruModel, GruScales, features
from workbench.training.torch_models import TorchGru, gru_from_torch
from workbench.models.second_order import fit_second_order
from workbench.training.adam import AdamConfig, train_adam
from workbench.training.records import Records


@dataclass(frozen=True)
class GruFitConfig:
    window: int = 512
    burn_in: int = 128
    batch: int = 32
    adam: AdamConfig = AdamConfig(max_iter=1200, eval_every=50, patience=6)


def _windows(records: Records, scales: GruScales, total: int):
    xs, ys = [], []
    for x, y in zip(records.inputs, records.outputs):
        if x.size >= total:
            xs.append(torch.as_tensor(features(x, scales), dtype=torch.float32))
            ys.append(torch.as_tensor((y - scales.y_mean) / scales.y_std, dtype=torch.float32))
    return xs, ys


def fit_gru(config: GruConfig, fit: GruFitConfig, train: Records, val: Records, *,
            progress=None) -> tuple[GruModel, dict]:
    total = fit.window + fit.burn_in
    train.require(total, what="GRU")
    x, y = train.joined()
    scales = GruScales.fit(x, y)
    torch.manual_seed(fit.adam.seed)
    net = TorchGru(config.hidden)
    xs, ys = _windows(train, scales, total)
    lengths = torch.tensor([s.shape[0] - total for s in xs], dtype=torch.float64)
    weights = (lengths + 1) / (lengths + 1).sum()

    def batch_loss(gen):
        seg = torch.multinomial(weights, fit.batch, replacement=True, generator=gen)
        starts = (torch.rand(fit.batch, generator=gen, dtype=torch.float64)
                  * (lengths[seg] + 1)).long()
        X = torch.stack([xs[s][a:a + total] for s, a in zip(seg.tolist(), starts.tolist())])
        Y = torch.stack([ys[s][a:a + total] for s, a in zip(seg.tolist(), starts.tolist())])
        return ((net(X)[:, fit.burn_in:] - Y[:, fit.burn_in:]) ** 2).mean()

    vx, vy = _windows(val, scales, total) if val else ([], [])
    if not vx:
        vx, vy = xs[-1:], ys[-1:]  # no usable validation segment: fall back to training data

    def validate():
        with torch.no_grad():
            se, n = 0.0, 0
            for X, Y in zip(vx, vy):
                e = net(X[None])[0, fit.burn_in:] - Y[fit.burn_in:]
                se += float((e**2).sum())
                n += e.numel()
        return float(np.sqrt(se / n) * scales.y_std)

    report = train_adam(net, batch_loss, validate, fit.adam, progress=progress)
    if not np.isfinite(report["best_val"]):
        raise ConfigError("GRU training produced no finite validation score")
    model = gru_from_torch(config, scales, train.rate_hz, net.double())
    if config.inverse:  # the IFTSMC's u_eq needs eq. 9's plant, identified on the same record
        plant2 = fit_second_order(list(zip(train.inputs, train.outputs)), train.rate_hz)
        model.second_order = plant2.as_dict()
        report = {**report, "second_order": plant2.as_dict()}
    return model, report
