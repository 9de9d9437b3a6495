"""NARMAX by Adam with the L2 penalty of `000_…` eq. 6, through the torch twin: one-step
(windows of one prediction) or simulation error (free runs over windows, backpropagated
through time). Slower than Levenberg–Marquardt on small nets; there for larger ones and to
reproduce the papers that train this way."""

from __future__ import annotations

import numpy as np
import torch

from workbench.models.narmax import NarmaxModel
from workbench.training.torch_models import TorchNarmax
from workbench.training.adam import AdamConfig, train_adam
from workbench.training.narmax_fit import _creep_states, _problem, _validation
from workbench.training.records import Records


def fit_narmax_adam(model: NarmaxModel, train: Records, val: Records, *, window: int,
                    batch: int, adam: AdamConfig, progress=None) -> dict:
    """Train ``model`` in place; ``window`` = na + 1 is one-step training."""
    na = model.config.na
    p = _problem(model, train, window, one_step=window == na + 1)
    Z = _creep_states(model, model.theta, p)
    X = torch.as_tensor(p.X)
    Y = torch.as_tensor(p.Y)
    Zt = torch.as_tensor(Z)
    net = TorchNarmax(model)
    c = net.c

    def batch_loss(gen):
        idx = torch.randint(0, p.starts.size, (batch,), generator=gen)
        s0 = torch.as_tensor(p.starts)[idx]
        rows = s0[:, None] + torch.arange(na, window)[None, :]
        first = s0[:, None] + (na - 1 - torch.arange(na))[None, :]
        hist = Y[first] - Zt[first] @ c
        out = net(X[rows], hist, Zt[s0 + na - 1])
        return ((out - Y[rows]) ** 2).mean()

    score = _validation(model, val, max(window, 2000)) if val else None

    def validate():
        theta = net.theta()
        return score(theta) if score else float(batch_loss(torch.Generator().manual_seed(0)))

    report = train_adam(net, batch_loss, validate, adam, progress=progress)
    model.theta = np.ascontiguousarray(net.theta())
    return report
