"""Fit a state-space model by the subspace-encoder method (Beintema, Tóth & Schoukens, L4DC 2021;
Automatica 2023, §3): the truncated simulation loss — the mean squared output error over many
short sections [k, k + T) of the training record, each simulated from the encoder's estimate of
its state from the past window — with normalised signals, early stopping on the validation
split's free run (the torch-free runtime's own simulation of every validation segment from its
first ``span`` samples), trained in torch.

Two choices differ from the papers, both for a 10-minute budget on two CPU cores, and both
measured on the regenerated Bouc–Wen benchmark (docs/models.md):

- the optimiser is L-BFGS with a strong-Wolfe line search on the full, deterministic batch of
  sections every ``stride`` samples (``--algorithm adam`` gives the papers' mini-batch Adam,
  which stalled near the best linear model's error in the same time);
- the network starts as the least-squares ARX model realised in state space with whitened
  states (`linear_start`), the best-linear-approximation start of the SUBNET follow-up work.

The iteration budget follows the validation error, not a fixed count: training stops after
its best free-run RMSE gained under 0.5 % over ``patience`` validations, at ``max_iter`` loss
evaluations or at the wall-clock ``time_budget_s``, whichever comes first, and keeps the best
model seen.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from workbench.errors import ConfigError
from workbench.models.ss import NETS, SsConfig, SsModel, SsScales
from workbench.training.records import Records


@dataclass(frozen=True)
class SsFitConfig:
    algorithm: str = "lbfgs"  # or "adam", the papers' optimiser (slower to converge on a CPU)
    sections: int = 100  # T: steps simulated per section (the truncated loss's horizon)
    stride: int | None = None  # lbfgs: a section starts every `stride` samples (default T)
    batch: int = 256  # adam: random sections per step
    lr: float | None = None  # default 1 (lbfgs, scaled by its line search) or 2e-3 (adam)
    max_iter: int = 100_000  # loss evaluations (lbfgs) or steps (adam)
    eval_every: int = 20  # lbfgs iterations (adam: ×10 steps) between validations
    patience: int = 20  # stop once the best free run gained under 0.5 % over this many checks
    time_budget_s: float = 420.0  # wall clock; the best model so far is kept when it runs out
    seed: int = 0

    def __post_init__(self) -> None:
        if self.algorithm not in ("lbfgs", "adam"):
            raise ConfigError(f"ss: --algorithm is lbfgs or adam, got {self.algorithm!r}")
        for name in ("sections", "stride", "batch", "max_iter", "eval_every", "patience"):
            if getattr(self, name) is not None and getattr(self, name) < 1:
                raise ConfigError(f"ss: --{name.replace('_', '-')} must be ≥ 1, got "
                                  f"{getattr(self, name)}")
        if self.lr is not None and not (math.isfinite(self.lr) and self.lr > 0):
            raise ConfigError(f"ss: --lr must be a positive number, got {self.lr}")
        if not (math.isfinite(self.time_budget_s) and self.time_budget_s > 0):
            raise ConfigError("ss: --time-budget must be a positive number of seconds, got "
                              f"{self.time_budget_s}")


class _Mlp(torch.nn.Module):
    """L z + W2 tanh(W1 z + b1) + b2, the papers' network with a linear bypass."""

    def __init__(self, n_in: int, n_hidden: int, n_out: int):
        super().__init__()
        self.inner = torch.nn.Linear(n_in, n_hidden)
        self.outer = torch.nn.Linear(n_hidden, n_out)
        self.bypass = torch.nn.Linear(n_in, n_out, bias=False)

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        return self.bypass(z) + self.outer(torch.tanh(self.inner(z)))

    def arrays(self) -> dict[str, np.ndarray]:
        get = lambda p: p.detach().to(torch.float64).numpy().copy()  # noqa: E731
        return {"W1": get(self.inner.weight), "b1": get(self.inner.bias),
                "W2": get(self.outer.weight), "b2": get(self.outer.bias),
                "L": get(self.bypass.weight)}


class TorchSs(torch.nn.Module):
    """The trainable twin of `SsModel`."""

    def __init__(self, config: SsConfig):
        super().__init__()
        c = config
        self.config = c
        self.enc = _Mlp(c.na + c.nb, c.encoder_hidden, c.nx)
        self.f = _Mlp(c.nx + 1, c.hidden, c.nx)
        self.h = _Mlp(c.nx, c.output_hidden, 1)

    def forward(self, past: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """Shape: past (B, nb + na), u (B, T) -> predicted outputs (B, T), normalised.

        The same function as x ← f([x, u]) then ȳ = h(x), arranged for speed on a CPU, where
        the per-operation overhead of small matrices dominates: the input's share of f's
        hidden layer and bypass is computed for all T steps at once, so each sequential step is
        two fused multiply-adds and a tanh; h, which feeds nothing back, runs once on all the
        states afterwards."""
        nx, f = self.config.nx, self.f
        W1, L = f.inner.weight, f.bypass.weight
        u3 = u.t().unsqueeze(-1)  # time first: one step's slice is contiguous (and unbind
        pre_hidden = (u3 * W1[:, nx] + f.inner.bias).unbind(0)  # back-propagates as one stack)
        pre_out = (u3 * L[:, nx] + f.outer.bias).unbind(0)  # T × (B, H) and T × (B, nx)
        W1x, Lx, W2 = W1[:, :nx].t(), L[:, :nx].t(), f.outer.weight.t()
        x = self.enc(past)
        states = [x]
        for t in range(u.shape[1] - 1):
            hidden = torch.tanh(torch.addmm(pre_hidden[t], x, W1x))
            x = torch.addmm(torch.addmm(pre_out[t], x, Lx), hidden, W2)
            states.append(x)
        return self.h(torch.stack(states, dim=1))[..., 0]

    def weights(self) -> dict[str, np.ndarray]:
        return {f"{net}.{k}": v for net in NETS for k, v in getattr(self, net).arrays().items()}


def _sections(train: Records, scales: SsScales, span: int, T: int):
    """The normalised record, joined, and every valid section start (past window and T steps
    inside one segment)."""
    us, ys, starts, offset = [], [], [], 0
    for u, y in zip(train.inputs, train.outputs):
        us.append((u - scales.u_mean) / scales.u_std)
        ys.append((y - scales.y_mean) / scales.y_std)
        if u.size >= span + T:
            starts.append(offset + np.arange(span, u.size - T + 1))
        offset += u.size
    if not starts:
        longest = max(u.size for u in train.inputs)
        raise ConfigError(f"ss: the encoder window ({span} samples) and a section ({T} steps) "
                          f"need {span + T} samples in one segment, but the longest training "
                          f"segment has {longest}; use smaller --na/--nb/--sections or a "
                          "longer record")
    return (torch.as_tensor(np.concatenate(us), dtype=torch.float32),
            torch.as_tensor(np.concatenate(ys), dtype=torch.float32),
            torch.as_tensor(np.concatenate(starts)))


def validation_rmse(model: SsModel, records: Records) -> float:
    """Free-run RMSE over the records, each from its first ``span`` samples [output unit]."""
    se, n = 0.0, 0
    for u, y in zip(records.inputs, records.outputs):
        if u.size <= model.config.span + 1:
            continue
        e = model.simulate(u, y_init=y)[model.config.span:] - y[model.config.span:]
        se += float(e @ e) if np.all(np.isfinite(e)) else math.inf
        n += e.size
    return math.sqrt(se / n) if n else math.nan


def _gather(U, Y, k, config: SsConfig, T: int):
    """Sections starting at the indices k: encoder windows (m, nb + na), inputs and targets
    (m, T)."""
    iu = k[:, None] - torch.arange(config.nb, 0, -1)[None, :]
    iy = k[:, None] - torch.arange(config.na, 0, -1)[None, :]
    future = k[:, None] + torch.arange(T)[None, :]
    return torch.cat([U[iu], Y[iy]], dim=1), U[future], Y[future]


def _stepper(net: TorchSs, fit: SsFitConfig, data, gen: torch.Generator):
    """A function running one stretch of optimisation between validations; it returns the mean
    training loss (normalised MSE) and the loss evaluations it used.

    lbfgs: the full batch of sections every ``stride`` samples, deterministic, so L-BFGS with
    a strong-Wolfe line search applies; adam: random mini-batches, as in the papers."""
    U, Y, starts = data
    cfg, T = net.config, fit.sections
    if fit.algorithm == "lbfgs":
        batch = _gather(U, Y, starts[::fit.stride or T], cfg, T)
        opt = torch.optim.LBFGS(net.parameters(), lr=fit.lr or 1.0, max_iter=fit.eval_every,
                                history_size=50, line_search_fn="strong_wolfe",
                                tolerance_grad=1e-12, tolerance_change=1e-15)
        count = [0]

        def closure():
            opt.zero_grad()
            loss = torch.mean((net(*batch[:2]) - batch[2]) ** 2)
            loss.backward()
            count[0] += 1
            return loss

        def lbfgs_step():
            before = count[0]
            loss = float(opt.step(closure).detach())
            return loss, count[0] - before
        return lbfgs_step
    opt = torch.optim.Adam(net.parameters(), lr=fit.lr or 2e-3)

    def adam_step():
        total = 0.0
        for _ in range(10 * fit.eval_every):
            k = starts[torch.randint(starts.numel(), (fit.batch,), generator=gen)]
            past, u, y = _gather(U, Y, k, cfg, T)
            loss = torch.mean((net(past, u) - y) ** 2)
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += float(loss.detach())
        return total / (10 * fit.eval_every), 10 * fit.eval_every
    return adam_step


def fit_ss(config: SsConfig, fit: SsFitConfig, train: Records, val: Records, *,
           progress: Callable[[int, float, float], None] | None = None) -> tuple[SsModel, dict]:
    """Train on ``train``, stop early on ``val``'s free run; returns the model and a report."""
    T, span = fit.sections, config.span
    for i, (u, y) in enumerate(zip(train.inputs, train.outputs)):
        bad = np.flatnonzero(~(np.isfinite(u) & np.isfinite(y)))
        if bad.size:
            raise ConfigError(f"ss: training segment {i}, sample {bad[0]} is not finite; "
                              "repair the record and rebuild the dataset")
    u, y = train.joined()
    scales = SsScales.fit(u, y)
    U, Y, starts = _sections(train, scales, span, T)
    val = val if val and max(v.size for v in val.inputs) > span + 1 else None
    torch.manual_seed(fit.seed)
    gen = torch.Generator().manual_seed(fit.seed)
    threads = torch.get_num_threads()
    # One thread: on these small matrices a second one costs more in synchronisation than it
    # computes (measured 72 ms vs 422 ms CPU per step of 256 sections of 80 on 2 busy cores).
    torch.set_num_threads(1)
    try:
        return _train(config, fit, scales, (U, Y, starts), train.rate_hz, val, gen, progress)
    finally:
        torch.set_num_threads(threads)


def linear_start(net: TorchSs, U: torch.Tensor, Y: torch.Tensor, rows: torch.Tensor) -> dict:
    """Start from the least-squares ARX(n, n) model, n = nx, realised in observer canonical
    form, so the network is the best linear model before the first step and the MLPs learn
    what is nonlinear (the BLA initialisation of the subspace encoder; it cuts the iterations a
    CPU budget has to spare). With ŷ_k = Σ_j a_j y_{k−j} + b_j u_{k−j}:

        x_{k+1} = A x_k + B u_k,  ȳ_k = x_{k,1},  A = [a | I; 0], B = b,
        x_{k,i} = Σ_{j≥i} a_j y_{k−1−j+i} + b_j u_{k−1−j+i}  (the encoder's linear bypass).

    The MLPs' output layers are scaled to 1 % so they start near zero but not at a saddle.
    An unstable linear fit is not used (the default initialisation stays)."""
    c = net.config
    n = c.nx
    if n > min(c.na, c.nb):
        return {"used": False, "why": f"nx = {n} exceeds the encoder window (na, nb)"}
    k = rows.numpy()
    Yn, Un = Y.double().numpy(), U.double().numpy()
    lags = np.arange(1, n + 1)
    X = np.concatenate([Yn[k[:, None] - lags], Un[k[:, None] - lags]], axis=1)
    theta = np.linalg.lstsq(X, Yn[k], rcond=None)[0]
    a, b = theta[:n], theta[n:]
    A = np.zeros((n, n))
    A[:, 0], A[:-1, 1:] = a, np.eye(n - 1)
    radius = float(np.max(np.abs(np.linalg.eigvals(A))))
    rmse = float(np.sqrt(np.mean((X @ theta - Yn[k]) ** 2)))
    if not radius < 1.0:
        return {"used": False, "why": f"the ARX fit is unstable (spectral radius {radius:.4g})"}
    E = np.zeros((n, c.nb + c.na))
    for i in range(1, n + 1):
        for j in range(i, n + 1):
            m = 1 + j - i  # lag of this term
            E[i - 1, c.nb - m] += b[j - 1]
            E[i - 1, c.nb + c.na - m] += a[j - 1]
    C = np.zeros((1, n))
    C[0, 0] = 1.0
    A, b, C, E = _whiten(A, b, C, E, X, n)
    with torch.no_grad():
        for mlp, L in ((net.enc, E), (net.f, np.concatenate([A, b[:, None]], axis=1)),
                       (net.h, C)):
            mlp.bypass.weight.copy_(torch.as_tensor(L))
            mlp.outer.weight.mul_(1e-2)
            mlp.outer.bias.zero_()
    return {"used": True, "one_step_rmse_normalised": rmse, "spectral_radius": radius}


def _whiten(A, b, C, E, X, n):
    """Change the state basis so the linear model's states are uncorrelated with unit variance
    on the training data: observer-form states are nearly collinear at a high sample rate (each
    is almost the output), which leaves the tanh layers badly conditioned. Shapes are kept.
    X holds the one-step regressors [y lags, u lags], (m, 2n)."""
    y_lags, u_lags = X[:, :n], X[:, n:]
    states = np.stack([np.sum(y_lags[:, :n - i] * A[i:, 0][None, :], axis=1)
                       + np.sum(u_lags[:, :n - i] * b[i:][None, :], axis=1)
                       for i in range(n)], axis=1)
    cov = np.cov(states, rowvar=False) + 1e-12 * np.eye(n)
    vals, vecs = np.linalg.eigh(cov)
    S = vecs @ np.diag(vals ** -0.5) @ vecs.T
    Si = np.linalg.inv(S)
    return S @ A @ Si, S @ b, C @ Si, S @ E


def _plateau(bests: list[float], patience: int) -> bool:
    """Whether the best validation error gained under 0.5 % over the last ``patience`` checks.

    The gain is cumulative over the window, not required of one check: the validation free run
    of a noisy record falls by a steady ~0.1 % a check long after the fast phase (Bouc–Wen,
    7.4 µm of noise over a ~5 µm model error), which a per-check 0.5 % rule took for a plateau
    while the test errors were still falling (docs/models.md)."""
    return len(bests) > patience and bests[-1] > bests[-1 - patience] * (1 - 5e-3)


def _train(config, fit, scales, data, rate_hz, val, gen, progress):
    U, Y, starts = data
    net = TorchSs(config)
    start = linear_start(net, U, Y, starts)
    step = _stepper(net, fit, data, gen)
    best = {"val": math.inf, "weights": net.weights(), "iteration": 0}
    curve, started, evals, bests = [], time.perf_counter(), 0, []
    reason = f"max_iter ({fit.max_iter} loss evaluations)"
    while evals < fit.max_iter:
        loss, used = step()
        evals += used
        candidate = SsModel(config, scales, rate_hz, net.weights())
        train_rmse = math.sqrt(loss) * scales.y_std if math.isfinite(loss) else math.inf
        score = validation_rmse(candidate, val) if val else train_rmse
        curve.append({"iteration": evals, "train_rmse": train_rmse, "val": score,
                      "seconds": time.perf_counter() - started})
        if progress is not None:
            progress(evals, train_rmse, score)
        if not math.isfinite(loss):
            reason = f"diverged after {evals} evaluations: kept the best model (lower --lr)"
            break
        if score < best["val"]:
            best = {"val": score, "weights": candidate.weights, "iteration": evals}
        bests.append(best["val"])
        if _plateau(bests, fit.patience):
            reason = f"validation plateau (under a 0.5 % gain over {fit.patience} checks)"
            break
        if time.perf_counter() - started > fit.time_budget_s:
            reason = f"time budget of {fit.time_budget_s:g} s"
            break
    if not math.isfinite(best["val"]):
        raise ConfigError("ss: training produced no finite validation score; lower --lr or "
                          "check the data")
    report = {"best_val": best["val"], "best_iteration": best["iteration"], "reason": reason,
              "iterations": evals, "curve": curve, "algorithm": fit.algorithm,
              "validation": "free run" if val else
              "training loss (no validation segment is long enough)",
              "sections": fit.sections, "linear_start": start, "diverged": None}
    return SsModel(config, scales, rate_hz, best["weights"]), report
