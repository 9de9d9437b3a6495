"""Adam with an L2 weight penalty (`000_…` eq. 6: Σ EᵀE + a1·tr(WʰWʰᵀ) + a2·tr(WᵒWᵒᵀ)),
early stopping on a validation score, and a guard against divergence.

A run whose loss turns NaN/inf or explodes stops at once, restores the best checkpoint and
says so in its report (``diverged``); the caller decides how loudly to fail.
"""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import torch


@dataclass(frozen=True)
class AdamConfig:
    lr: float = 3e-3
    l2: float = 1e-6  # a1 = a2: penalty on weight matrices (biases are not penalised)
    max_iter: int = 2000
    eval_every: int = 50
    patience: int = 6  # evaluations without improvement
    clip: float = 1.0  # gradient-norm clipping
    seed: int = 0


def l2_penalty(net: torch.nn.Module) -> torch.Tensor:
    """tr(WWᵀ) summed over weight matrices: the squared Frobenius norms."""
    import torch  # here, not at the top: a NARMAX fitted by LM takes AdamConfig, not torch

    terms = [(p**2).sum() for name, p in net.named_parameters() if p.ndim >= 2]
    return torch.stack(terms).sum() if terms else torch.zeros(())


def train_adam(net: torch.nn.Module, batch_loss: Callable[[torch.Generator], torch.Tensor],
               validate: Callable[[], float], config: AdamConfig, *,
               progress: Callable[[int, float, float], None] | None = None) -> dict:
    """Minimise ``batch_loss(generator) + l2 · penalty``; evaluate ``validate()`` (lower is
    better) every ``eval_every`` iterations; keep the best parameters in ``net``."""
    import torch

    gen = torch.Generator().manual_seed(config.seed)
    opt = torch.optim.Adam(net.parameters(), lr=config.lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, config.max_iter, config.lr / 20)
    best = {"score": math.inf, "state": copy.deepcopy(net.state_dict()), "iteration": 0}
    curve, started, stale, first_loss = [], time.perf_counter(), 0, None
    report = {"diverged": None, "reason": "max_iter"}
    for it in range(1, config.max_iter + 1):
        loss = batch_loss(gen)
        total = loss + config.l2 * l2_penalty(net)
        value = float(loss.detach())
        first_loss = first_loss if first_loss is not None else value
        if not math.isfinite(value) or value > 1e6 * max(first_loss, 1e-12):
            report["diverged"] = (f"training diverged at iteration {it} (loss {value:.3g}); "
                                  f"kept the best checkpoint (iteration {best['iteration']}) — "
                                  "lower --lr or check the data")
            report["reason"] = "diverged"
            break
        opt.zero_grad()
        total.backward()
        torch.nn.utils.clip_grad_norm_(net.parameters(), config.clip)
        opt.step()
        sched.step()
        if it % config.eval_every == 0 or it == config.max_iter:
            score = validate()
            curve.append({"iteration": it, "train_loss": value, "val": score})
            if progress is not None:
                progress(it, value, score)
            if score < best["score"]:
                best.update(score=score, state=copy.deepcopy(net.state_dict()), iteration=it)
                stale = 0
            else:
                stale += 1
                if stale >= config.patience:
                    report["reason"] = "early stopping"
                    break
    net.load_state_dict(best["state"])
    report.update(best_val=best["score"], best_iteration=best["iteration"], curve=curve,
                  seconds=time.perf_counter() - started)
    return report
