"""Fit the two-network models: the cascade (`001_…` §II) and F / F⁻¹ (`004_…` eq. 9–13)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from workbench.datasets import lagged
from workbench.errors import ConfigError
from workbench.models.composite import CascadeModel, InverseMotionModel
from workbench.models.narmax import NarmaxConfig
from workbench.training.torch_models import TorchMLP, TorchNarmax
from workbench.training.adam import AdamConfig, train_adam
from workbench.training.narmax_fit import NarmaxFitConfig, fit_narmax
from workbench.training.records import Records


def fit_cascade(hys_config: NarmaxConfig, dyn_config: NarmaxConfig, fit: NarmaxFitConfig,
                hys: tuple[Records, Records], dyn: tuple[Records, Records], *,
                progress=None) -> tuple[CascadeModel, dict]:
    """Hysteresis submodel on the fixed-frequency records (f := measured y), then the dynamic
    submodel on the varied-frequency records with f from the hysteresis submodel's free run."""
    hys_model, hys_report = fit_narmax(hys_config, fit, *hys, progress=_tag(progress, "hys"))

    def through(records: Records) -> Records:
        f = [hys_model.simulate(u, y_init=y) for u, y in zip(records.inputs, records.outputs)]
        return Records(f, records.outputs, records.rate_hz, records.at_rest)

    dyn_model, dyn_report = fit_narmax(dyn_config, fit, through(dyn[0]), through(dyn[1]),
                                       progress=_tag(progress, "dyn"))
    return CascadeModel(hys_model, dyn_model), {"hysteresis": hys_report, "dynamic": dyn_report}


def _tag(progress, prefix):
    if progress is None:
        return None
    return lambda stage, it, tr, val: progress(f"{prefix} {stage}", it, tr, val)


@dataclass(frozen=True)
class InverseFitConfig:
    hidden: int = 10
    batch: int = 1024
    adam: AdamConfig = AdamConfig(lr=3e-3, max_iter=4000, eval_every=200, patience=6)


def fit_inverse_motion(f_config: NarmaxConfig, fit: NarmaxFitConfig, inv: InverseFitConfig,
                       train: Records, val: Records, *, progress=None
                       ) -> tuple[InverseMotionModel, dict]:
    """F by Levenberg–Marquardt; F⁻¹ by Adam through the frozen F (eq. 13)."""
    if f_config.roles != ("displacement", "end_effector"):
        raise ConfigError("the motion estimator maps displacement (stack) to end_effector")
    if f_config.nk != 0 or f_config.creep_taus_s:
        raise ConfigError("the motion estimator needs nk = 0 (y(k) is its input, eq. 9) and "
                          "no creep bank")
    F, f_report = fit_narmax(f_config, fit, train, val, progress=_tag(progress, "F"))
    model = InverseMotionModel(F, np.zeros((inv.hidden, 1)), np.zeros(inv.hidden),
                               np.zeros(inv.hidden))
    terms = model.inverse_terms()
    na, nb, s = f_config.na, f_config.nb, F.scales

    def batches(records: Records):
        rows_inv, hist, exo, target = [], [], [], []
        for y, y_ef in zip(records.inputs, records.outputs):
            seg = {"displacement": y, "end_effector": y_ef}
            span = max(na, nb)
            if y.size <= span + 1:
                continue
            rows_inv.append(lagged(seg, terms))
            X = F.lags.exogenous(y, s)  # F's own columns; the y(k) slots are replaced below
            yn = (y_ef - s.y_mean) / s.y_std
            k = np.arange(span, y.size)
            hist.append(np.stack([yn[k - i] for i in range(1, na + 1)], axis=1))
            exo.append(X[k])
            target.append(yn[k])
            rows_inv[-1] = rows_inv[-1][-k.size:]
        if not rows_inv:
            raise ConfigError("no segment is long enough for the motion estimator's lags")
        return [np.concatenate(a) for a in (rows_inv, hist, exo, target)]

    R, H, E, T = batches(train)
    x_mean, x_std = R.mean(axis=0), R.std(axis=0)
    x_std[x_std == 0] = 1.0
    tensors = [torch.as_tensor(a) for a in ((R - x_mean) / x_std, H, E, T)]
    Rv, Hv, Ev, Tv = batches(val) if val else (R, H, E, T)
    vt = [torch.as_tensor(a) for a in ((Rv - x_mean) / x_std, Hv, Ev, Tv)]
    net_f = TorchNarmax(F)
    for p in net_f.parameters():
        p.requires_grad_(False)
    torch.manual_seed(inv.adam.seed)
    net = TorchMLP(len(terms), inv.hidden, 1).double()

    def through_f(xr, hist, exo):
        """F with its y(k) columns rebuilt from F⁻¹'s output (value, increment, |increment|)."""
        y_hat = net(xr)[:, 0]  # normalised in F's input scale
        previous = exo[:, 0] - exo[:, 1] * (s.du_std / s.u_std)  # y(k−1), from the data
        exo = exo.clone()
        exo[:, 0] = y_hat
        if F.config.form == "hysteretic":
            inc = (y_hat - previous) * (s.u_std / s.du_std)
            exo[:, 1] = inc
            exo[:, 1 + nb] = inc.abs()
        z = torch.zeros(hist.shape[0], 0, dtype=torch.float64)
        return net_f(exo[:, None, :], hist, z)[:, 0]

    def batch_loss(gen):
        idx = torch.randint(0, tensors[0].shape[0], (inv.batch,), generator=gen)
        xr, hist, exo, target = (t[idx] for t in tensors)
        return ((through_f(xr, hist, exo) - target) ** 2).mean()

    def validate():
        with torch.no_grad():
            return float(((through_f(*vt[:3]) - vt[3]) ** 2).mean().sqrt()) * s.y_std

    report = train_adam(net, batch_loss, validate, inv.adam,
                        progress=lambda it, lo, v: progress and progress("F⁻¹", it, lo, v))
    model.W1 = net.hidden.weight.detach().numpy().copy()
    model.b1 = net.hidden.bias.detach().numpy().copy()
    model.W2 = net.out.weight.detach().numpy()[0].copy()
    model.b2 = float(net.out.bias.detach()[0])
    model.x_mean, model.x_std = x_mean, x_std
    return model, {"estimator": f_report, "inverse": report}
