"""Fit a NARMAX model: Levenberg–Marquardt on one-step error, then on simulation error over
ever longer windows (multiple shooting), with early stopping on the validation free run.

Why the schedule: a one-step fit is cheap and a good start, but one-step-trained models of
hysteretic systems can drift in free run no better than a linear ARX model; output-error
training on short windows then long ones (200 → 2000 → 20000 samples) makes the model good
at what a controller needs, and the long windows are what identify the slow creep gains.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from workbench.analysis.covariance import jacobian_covariance
from workbench.errors import ConfigError
from workbench.models import narmax_kernels as NK
from workbench.models.features import Scales
from workbench.models.narmax import NarmaxConfig, NarmaxModel, initial_theta
from workbench.training.lm import levenberg_marquardt
from workbench.training.records import Records

MAX_ROWS = 400_000  # Jacobian rows per LM stage (memory: rows × parameters × 8 B)


@dataclass(frozen=True)
class NarmaxFitConfig:
    windows: tuple[int, ...] = (200, 2000, 20000)  # simulation-error stages; () for one-step only
    max_iter: int = 1000  # per stage: a cap; the validation error stops a stage (`patience`)
    patience: int = 15  # iterations without a better validation score
    val_window: int = 2000  # validation simulation windows (at least this, else the stage's)
    seed: int = 0


@dataclass
class _Problem:
    X: np.ndarray
    Y: np.ndarray
    seg_start: np.ndarray  # first row of each segment in X/Y
    creep0: list[np.ndarray]  # each segment's initial creep levels
    starts: np.ndarray
    L: int

    @property
    def rows(self) -> int:
        return self.starts.size * (self.L - self.na)

    na: int = 0


def _problem(model: NarmaxModel, records: Records, L: int, one_step: bool) -> _Problem:
    na, s = model.config.na, model.scales
    X, Y, starts, offsets, creep0 = [], [], [], [0], []
    taus = np.asarray(model.config.creep_taus_s) * model.rate_hz
    for u, y, rest in zip(records.inputs, records.outputs, records.at_rest):
        n = u.size
        X.append(model.lags.exogenous(u, s))
        Y.append((y - s.y_mean) / s.y_std)
        creep0.append(NK.creep_start(Y[-1], taus, rest))
        if n >= L:
            step = 1 if one_step else L
            starts.append(offsets[-1] + np.arange(0, n - L + 1, step))
        offsets.append(offsets[-1] + n)
    if not starts:
        raise ConfigError(f"no segment is {L} samples long")
    starts = np.concatenate(starts).astype(np.int64)
    per = L - na
    if starts.size * per > MAX_ROWS:  # evenly thinned, still covering every segment
        keep = np.linspace(0, starts.size - 1, MAX_ROWS // per).astype(np.int64)
        starts = starts[np.unique(keep)]
    p = _Problem(np.ascontiguousarray(np.concatenate(X)), np.concatenate(Y),
                 np.array(offsets[:-1]), creep0, starts, L)
    p.na = na
    return p


def _creep_states(model: NarmaxModel, theta: np.ndarray, p: _Problem) -> np.ndarray:
    ca = model.kernel_args()[-1]
    c = theta[theta.size - ca.size:]
    bounds = list(p.seg_start) + [p.Y.size]
    return np.concatenate([NK.creep_states(p.Y[a:b], c, ca, z0)
                           for a, b, z0 in zip(bounds, bounds[1:], p.creep0)])


def _residuals(model: NarmaxModel, p: _Problem):
    targets = p.Y[(p.starts[:, None] + np.arange(p.na, p.L)[None, :]).ravel()]
    args = model.kernel_args()

    def fn(theta, want_jac):
        Z = _creep_states(model, theta, p)
        out = np.empty(p.rows)
        J = np.empty((p.rows, theta.size)) if want_jac else np.empty((1, theta.size))
        NK.simulate(theta, *args, p.X, p.Y, Z, p.starts, p.L, want_jac, out, J)
        return out - targets, (J if want_jac else None)
    return fn


def _validation(model: NarmaxModel, val: Records, L: int):
    """Validation score: simulation RMSE over windows of L samples that start from measured
    history (a segment cut from mid-log starts with a creep state nobody knows; windows
    bound what that costs). Returns None when no validation segment is long enough."""
    longest = max(u.size for u in val.inputs)
    if longest <= model.config.na + 1:
        return None
    p = _problem(model, val, min(L, longest), one_step=False)
    fn = _residuals(model, p)
    y_std = model.scales.y_std

    def score(theta):
        e, _ = fn(theta, False)
        return float(np.sqrt(np.mean(e**2)) * y_std) if np.all(np.isfinite(e)) else np.inf
    return score


def fit_narmax(config: NarmaxConfig, fit: NarmaxFitConfig, train: Records, val: Records, *,
               stats: dict | None = None,
               progress: Callable[[str, int, float, float], None] | None = None) -> tuple[NarmaxModel, dict]:
    """Train on ``train``, stop early on ``val``; returns the model and a training report."""
    train.require(config.lags().span + 1, what="NARMAX")
    u, y = train.joined()
    scales = Scales.fit(u, y, stats, config.roles)
    model = NarmaxModel(config, scales, train.rate_hz, initial_theta(config, fit.seed))
    nc = len(config.creep_taus_s)
    report: dict = {"stages": []}
    best = {"theta": model.theta, "val": np.inf}
    prev_L = [0]
    last: dict = {}

    def run_stage(name, L, one_step, frozen=None):
        p = _problem(model, train, L, one_step)
        last.update(problem=p, frozen=frozen, stage=name)
        score_fn = _validation(model, val, max(L, fit.val_window)) if val else None
        if score_fn is not None and name.startswith("simulation") and L != prev_L[0]:
            best["val"] = np.inf  # a new criterion: the stage's first model sets its bar
        prev_L[0] = L
        started = time.perf_counter()
        since = [0]

        def on_iteration(it, theta, cost, lam):
            model.theta = theta
            score = score_fn(theta) if score_fn else np.sqrt(cost / p.rows) * scales.y_std
            if score < best["val"] and np.isfinite(score):
                best.update(theta=theta.copy(), val=score)
                since[0] = 0
            else:
                since[0] += 1
            if progress is not None:
                progress(name, it, np.sqrt(cost / p.rows) * scales.y_std, score)
            return since[0] < fit.patience

        result = levenberg_marquardt(model.theta, _residuals(model, p), max_iter=fit.max_iter,
                                     frozen=frozen, on_iteration=on_iteration)
        model.theta = best["theta"].copy()
        report["stages"].append({"stage": name, "window": L, "rows": p.rows,
                                 "iterations": result.iterations, "reason": result.reason,
                                 "train_rmse": float(np.sqrt(result.cost / p.rows) * scales.y_std),
                                 "val_free_run_rmse": best["val"],
                                 "seconds": time.perf_counter() - started})

    frozen = np.zeros(model.theta.size, dtype=bool)
    frozen[model.theta.size - nc:] = True  # creep gains need long free runs to be seen
    run_stage("one-step", config.na + 1, True, frozen)
    for L in fit.windows:
        longest = max(u.size for u in train.inputs)
        if L > longest:
            L = longest
        run_stage(f"simulation {L}", L, False)
        if L == longest:
            break
    report["best_val_free_run_rmse"] = best["val"]
    if fit.max_iter > 0:
        report["covariance"] = _covariance(model, last)
    return model, report


def _covariance(model: NarmaxModel, last: dict) -> dict:
    """σ²(JᵀJ)⁻¹ summary at the kept parameters on the last LM stage's residuals (the model
    early stopping kept, which may precede LM's final iterate: its J is formed again here)."""
    e, J = _residuals(model, last["problem"])(model.theta, True)
    if e.size <= J.shape[1]:  # too few residuals to say anything of the parameters' spread
        return {"available": False, "reason": f"{e.size} residuals for {J.shape[1]} "
                "parameters", "stage": last["stage"]}
    out = jacobian_covariance(J, e, frozen=last["frozen"])
    return {**out, "stage": last["stage"],
            "units": "residual in output σ (normalised), θ of the normalised network"}
