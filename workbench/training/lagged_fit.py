"""Fit the lag-window MLPs (multi-step NARMAX, MFNN2) on the loss of `000_…` eq. 6,
Σ EᵀE + a1 tr(WʰWʰᵀ) + a2 tr(WᵒWᵒᵀ), with early stopping on the validation rows.

Solver (``algorithm``): ``lm`` (default), Levenberg–Marquardt (`workbench.training.lm`) on the
residuals [E/√N; √l2·Wʰ; √l2·Wᵒ] — eq. 6 with a1 = a2 = l2 on the mean error — or ``adam``,
the paper's optimiser, on mini-batches. Why LM by default: the net is small (≈ 200 weights),
so its Jacobian over every row fits in memory, and a second-order method reaches a far lower
error than first-order steps in the same time — the NARMAX is trained the same way
(measured on `selfsensing250`, docs/control.md).

Two properties of the record are taken from the data before fitting:

- **The reading's latency** nk (``nk = None``): a reading that arrives a sensor period late
  responds to the command of the period before. `identify_latency` takes the lag at which
  the reading's increments correlate best with the command's.
- **Stale readings**: a reading bit-identical to the one before while the command moved is
  a sample that did not arrive (a late sensor repeats its last value). Rows whose window or
  targets hold one are left out: they would teach the network the sensor's jitter.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import torch
from threadpoolctl import threadpool_limits

from workbench.datasets import lagged
from workbench.errors import ConfigError
from workbench.models.lagged import LaggedConfig, LaggedModel, multistep_config
from workbench.training.adam import AdamConfig, train_adam
from workbench.training.lm import levenberg_marquardt
from workbench.training.records import Records
from workbench.training.torch_models import TorchMLP

MAX_LAG = 5  # latency candidates, samples
MAX_ROWS = 20_000  # LM Jacobian rows per output (memory: rows × outputs × weights × 8 B)


@dataclass(frozen=True)
class LaggedFitConfig:
    algorithm: str = "lm"
    batch: int = 1024
    adam: AdamConfig = AdamConfig(lr=3e-3, l2=1e-6, max_iter=6000, eval_every=200, patience=6)
    lm_iter: int = 300
    lm_patience: int = 20

    def __post_init__(self) -> None:
        if self.algorithm not in ("lm", "adam"):
            raise ConfigError(f"--algorithm is lm or adam for this family, got "
                              f"{self.algorithm!r}")


def identify_latency(records: Records, max_lag: int = MAX_LAG) -> int:
    """The lag (samples) at which the reading responds to the command: the peak of the
    correlation between the reading's increments Δy(k) and the command's Δu(k − i),
    i = 0 … ``max_lag``, over every segment. (A least-squares impulse response is useless
    here: the increments of a smooth excitation are nearly collinear, and on `selfsensing250`
    its largest weight falls on lag 2; the correlation peaks at the true lag 1, 0.89 against
    0.79 at lag 0.)"""
    du, dy = [], []
    for u, y in zip(records.inputs, records.outputs):
        if u.size > max_lag + 2:
            du.append(np.diff(u))
            dy.append(np.diff(y))
    if not du:
        raise ConfigError("too few samples to identify the reading's latency")
    corr = []
    for i in range(max_lag + 1):
        a = np.concatenate([d[max_lag:] for d in dy])
        b = np.concatenate([d[max_lag - i:d.size - i] for d in du])
        ok = a.std() > 0 and b.std() > 0
        corr.append(abs(float(np.corrcoef(a, b)[0, 1])) if ok else 0.0)
    if not max(corr) > 0:
        raise ConfigError("the reading does not respond to the command; nothing to identify")
    return int(np.argmax(corr))


def stale_readings(u: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Shape (n,) bool: y[k] repeats y[k−1] exactly while the command moved over the two
    periods before (a sample that did not arrive)."""
    stale = np.zeros(y.size, dtype=bool)
    if y.size > 2:
        moved = (u[2:] != u[1:-1]) | (u[1:-1] != u[:-2])
        stale[2:] = (y[2:] == y[1:-1]) & moved
    return stale


def resolve(config: LaggedConfig, train: Records) -> LaggedConfig:
    """``config`` with an ``nk = None`` (auto) latency identified from ``train``."""
    meta = config.meta
    if config.kind != "multistep" or meta.get("nk") is not None:
        return config
    nk = min(identify_latency(train), meta["horizon"] - 1)
    resolved = multistep_config(na=meta["na"], nb=meta["nb"], horizon=meta["horizon"], nk=nk,
                                hidden=config.hidden, form=config.form)
    return dataclasses.replace(resolved, meta={**resolved.meta, "nk_identified": True})


def _raw(config: LaggedConfig, records: Records) -> np.ndarray:
    terms = list(config.targets) + [config.base] + list(config.terms)
    fed_back = config.targets[0][0]
    rows = []
    for u, y in zip(records.inputs, records.outputs):
        seg = {"command": u, "displacement": y}
        r = lagged(seg, terms)
        if r.size and fed_back == "displacement":
            flags = {"displacement": stale_readings(u, y), "command": np.zeros(u.size, bool)}
            r = r[~lagged(flags, terms).any(axis=1)]
        rows.append(r)
    rows = [r for r in rows if r.size]
    if not rows:
        raise ConfigError(f"{config.kind}: no segment is long enough for these lags")
    return np.concatenate(rows)


def _normalisers(config: LaggedConfig, F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Levels by mean and std; increments (and their magnitudes) by their RMS, not centred,
    so that a vanishing increment is a zero input."""
    static = config.feature_map().static if config.equilibrium else np.ones(F.shape[1], bool)
    mean = np.where(static, F.mean(axis=0), 0.0)
    std = np.where(static, F.std(axis=0), np.sqrt(np.mean(F * F, axis=0)))
    std[~(std > 0)] = 1.0
    return mean, std


def fit_lagged(config: LaggedConfig, fit: LaggedFitConfig, train: Records, val: Records, *,
               progress=None) -> tuple[LaggedModel, dict]:
    config = resolve(config, train)
    nt = len(config.targets)
    fm = config.feature_map()
    raw = _raw(config, train)
    inc = raw[:, :nt] - raw[:, nt:nt + 1]
    F = fm.apply(raw[:, nt + 1:])
    x_mean, x_std = _normalisers(config, F)
    t_std = inc.std(axis=0)
    t_std[t_std == 0] = 1.0
    X, T = (F - x_mean) / x_std, inc / t_std
    if val:
        vr = _raw(config, val)
        Xv = (fm.apply(vr[:, nt + 1:]) - x_mean) / x_std
        Tv = (vr[:, :nt] - vr[:, nt:nt + 1]) / t_std
    else:
        Xv, Tv = X[-10_000:], T[-10_000:]
    rest = np.where(fm.static, 0.0, -x_mean / x_std) if config.equilibrium else None
    solver = _fit_lm if fit.algorithm == "lm" else _fit_adam
    weights, report = solver(config, fit, X, T, Xv, Tv, rest, progress)
    model = LaggedModel(config, x_mean, x_std, t_std, *weights, train.rate_hz)
    report.update(val_rmse_normalised=report["best_val"], algorithm=fit.algorithm,
                  latency_samples=int(config.meta.get("nk", 0)), rows=int(X.shape[0]),
                  rows_dropped_stale=int(sum(u.size for u in train.inputs)) - int(X.shape[0]))
    return model, report


class _Mlp:
    """eq. 4 on normalised rows, with the equilibrium's rest row ``rest`` (or None), its
    parameters packed as θ = [W1, b1, W2, b2] and its exact Jacobian for LM."""

    def __init__(self, d: int, hidden: int, nt: int, rest: np.ndarray | None):
        self.d, self.h, self.nt, self.rest = d, hidden, nt, rest
        self.size = hidden * d + hidden + nt * hidden + nt

    def unpack(self, theta: np.ndarray):
        h, d, nt = self.h, self.d, self.nt
        W1 = theta[:h * d].reshape(h, d)
        b1 = theta[h * d:h * d + h]
        W2 = theta[h * d + h:h * d + h + nt * h].reshape(nt, h)
        b2 = theta[h * d + h + nt * h:]
        return W1, b1, W2, b2

    def hidden(self, theta: np.ndarray, X: np.ndarray):
        W1, b1, _, _ = self.unpack(theta)
        a = np.tanh(X @ W1.T + b1)
        if self.rest is None:
            return a, None
        return a, np.tanh(self.rest @ W1.T + b1)

    def __call__(self, theta: np.ndarray, X: np.ndarray) -> np.ndarray:
        _, _, W2, b2 = self.unpack(theta)
        a, ar = self.hidden(theta, X)
        return (a - ar) @ W2.T if ar is not None else a @ W2.T + b2

    def jacobian(self, theta: np.ndarray, X: np.ndarray) -> np.ndarray:
        """Shape (n, nt, size): ∂ output / ∂θ."""
        n, (h, d, nt) = X.shape[0], (self.h, self.d, self.nt)
        _, _, W2, _ = self.unpack(theta)
        a, ar = self.hidden(theta, X)
        da = 1.0 - a * a
        J = np.zeros((n, nt, self.size))
        for i in range(nt):
            g = da * W2[i]  # (n, h)
            gW1 = g[:, :, None] * X[:, None, :]
            gb1 = g
            if ar is not None:
                gr = (1.0 - ar * ar) * W2[i]  # (h,)
                gW1 = gW1 - (gr[:, None] * self.rest[None, :])[None]
                gb1 = g - gr
            J[:, i, :h * d] = gW1.reshape(n, h * d)
            J[:, i, h * d:h * d + h] = gb1
            J[:, i, h * d + h + i * h:h * d + h + (i + 1) * h] = a - ar if ar is not None else a
            if ar is None:
                J[:, i, h * d + h + nt * h + i] = 1.0
        return J


def _initial(mlp: _Mlp, seed: int) -> np.ndarray:
    """torch's default Linear initialisation, seeded, so both solvers start alike."""
    torch.manual_seed(seed)
    net = TorchMLP(mlp.d, mlp.h, mlp.nt).double()
    return np.concatenate([net.hidden.weight.detach().numpy().ravel(),
                           net.hidden.bias.detach().numpy(),
                           net.out.weight.detach().numpy().ravel(),
                           net.out.bias.detach().numpy() * (mlp.rest is None)])


def _fit_lm(config, fit, X, T, Xv, Tv, rest, progress):
    mlp = _Mlp(X.shape[1], config.hidden, T.shape[1], rest)
    if X.shape[0] > MAX_ROWS:  # evenly thinned over the whole record
        keep = np.linspace(0, X.shape[0] - 1, MAX_ROWS).astype(np.int64)
        X, T = X[keep], T[keep]
    h, d, nt = mlp.h, mlp.d, mlp.nt
    weight = np.zeros(mlp.size, dtype=bool)
    weight[:h * d] = weight[h * d + h:h * d + h + nt * h] = True
    root_l2, scale = np.sqrt(fit.adam.l2), 1.0 / np.sqrt(X.shape[0] * nt)
    frozen = None if rest is None else np.arange(mlp.size) >= h * d + h + nt * h

    def residuals(theta, want):
        e = np.concatenate([((mlp(theta, X) - T) * scale).ravel(), root_l2 * theta[weight]])
        if not want:
            return e, None
        J = mlp.jacobian(theta, X).reshape(-1, mlp.size) * scale
        reg = np.zeros((int(weight.sum()), mlp.size))
        reg[np.arange(reg.shape[0]), np.flatnonzero(weight)] = root_l2
        return e, np.concatenate([J, reg])

    best = {"val": np.inf, "theta": None, "it": 0, "stale": 0}

    def on_iteration(it, theta, cost, lam):
        val = float(np.sqrt(np.mean((mlp(theta, Xv) - Tv) ** 2)))
        if progress is not None:
            progress(it, float(np.sqrt(cost)), val)
        if val < best["val"]:
            best.update(val=val, theta=theta.copy(), it=it, stale=0)
        else:
            best["stale"] += 1
        return best["stale"] < fit.lm_patience

    theta0 = _initial(mlp, fit.adam.seed)
    masks = config.causal_masks()
    if masks is not None:  # structural zeros: held at zero by LM
        zero = np.zeros(mlp.size, dtype=bool)
        zero[:h * d] = ~masks[0].ravel()
        zero[h * d + h:h * d + h + nt * h] = ~masks[1].ravel()
        theta0[zero] = 0.0
        frozen = zero if frozen is None else frozen | zero
    # one BLAS thread: on 200 × 200 systems threads only spin (on this project's shared 2-core
    # machine the fit took 20 s of CPU with two and 2.3 s with one)
    with threadpool_limits(limits=1, user_api="blas"):
        result = levenberg_marquardt(theta0, residuals, max_iter=fit.lm_iter, frozen=frozen,
                                     tol=1e-10, on_iteration=on_iteration)
    theta = best["theta"] if best["theta"] is not None else result.theta
    report = {"best_val": best["val"], "best_iteration": best["it"], "reason": result.reason,
              "iterations": result.iterations, "diverged": None}
    return mlp.unpack(theta), report


def _fit_adam(config, fit, X, T, Xv, Tv, rest, progress):
    Xt = torch.as_tensor(X, dtype=torch.float32)
    Tt = torch.as_tensor(T, dtype=torch.float32)
    Xvt = torch.as_tensor(Xv, dtype=torch.float32)
    Tvt = torch.as_tensor(Tv, dtype=torch.float32)
    torch.manual_seed(fit.adam.seed)
    net = TorchMLP(X.shape[1], config.hidden, T.shape[1])
    rest_t = None if rest is None else torch.as_tensor(rest, dtype=torch.float32)
    masks = config.causal_masks()
    if masks is not None:  # structural zeros: masked at every step, so their gradients vanish
        m1, m2 = (torch.as_tensor(m, dtype=torch.float32) for m in masks)
        with torch.no_grad():
            net.hidden.weight.mul_(m1)
            net.out.weight.mul_(m2)
        net.hidden.weight.register_hook(lambda g: g * m1)
        net.out.weight.register_hook(lambda g: g * m2)

    def out(x):
        return net(x) - net(rest_t[None]) if rest_t is not None else net(x)

    def batch_loss(gen):
        idx = torch.randint(0, Xt.shape[0], (fit.batch,), generator=gen)
        return ((out(Xt[idx]) - Tt[idx]) ** 2).mean()

    def validate():
        with torch.no_grad():
            return float(((out(Xvt) - Tvt) ** 2).mean().sqrt())

    report = train_adam(net, batch_loss, validate, fit.adam, progress=progress)
    net = net.double()
    b2 = net.out.bias.detach().numpy().copy() * (rest is None)
    weights = (net.hidden.weight.detach().numpy().copy(), net.hidden.bias.detach().numpy().copy(),
               net.out.weight.detach().numpy().copy(), b2)
    return weights, report
