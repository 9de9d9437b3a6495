"""Levenberg–Marquardt with the Gauss–Newton Hessian and gain-ratio damping (`001_…`
Algorithm 1), for small networks whose Jacobian fits in memory.

Minimises J(θ) = Σ e(θ)²: solve (JᵀJ + λI) μ = −Jᵀe (Cholesky; on failure λ ← 4λ), take the
gain ratio r = (J(θ) − J(θ+μ)) / (J(θ) − L(θ+μ)) with L the Gauss–Newton model's prediction,
λ ← 2λ if r < 0.25, λ ← λ/2 if r > 0.75, and accept μ only if the cost falls. Stops when the
relative decrease is below ``tol``, when no step reduces the cost, at ``max_iter``, or when
``on_iteration`` says so (early stopping).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg

ResidualFn = Callable[[np.ndarray, bool], tuple[np.ndarray, np.ndarray | None]]


@dataclass
class LMResult:
    theta: np.ndarray
    cost: float
    iterations: int
    reason: str
    history: list[dict] = field(default_factory=list)


def levenberg_marquardt(theta: np.ndarray, residuals: ResidualFn, *, max_iter: int = 100,
                        lam: float = 1e-2, tol: float = 1e-8, frozen: np.ndarray | None = None,
                        on_iteration: Callable[[int, np.ndarray, float, float], bool] | None = None
                        ) -> LMResult:
    """``residuals(θ, want_jacobian) -> (e, J)``; ``frozen`` masks parameters held fixed."""
    e, J = residuals(theta, True)
    cost = float(e @ e)
    history = [{"iteration": 0, "cost": cost, "lambda": lam}]
    reason = "max_iter"
    for it in range(1, max_iter + 1):
        if frozen is not None:
            J[:, frozen] = 0.0
        G = J.T @ e
        R = J.T @ J
        step = None
        while lam < 1e12:
            try:
                factor = scipy.linalg.cho_factor(R + lam * np.eye(R.shape[0]), check_finite=False)
            except (np.linalg.LinAlgError, ValueError):
                lam *= 4.0
                continue
            mu = -scipy.linalg.cho_solve(factor, G, check_finite=False)
            e_new, _ = residuals(theta + mu, False)
            cost_new = float(e_new @ e_new) if np.all(np.isfinite(e_new)) else np.inf
            linear = e + J @ mu
            predicted = cost - float(linear @ linear)
            ratio = (cost - cost_new) / predicted if predicted > 0 else -1.0
            if ratio < 0.25:
                lam *= 2.0
            elif ratio > 0.75:
                lam /= 2.0
            if cost_new < cost:
                step = mu
                break
        if step is None:
            reason = "no step reduces the cost"
            break
        theta = theta + step
        e, J = residuals(theta, True)
        previous, cost = cost, float(e @ e)
        history.append({"iteration": it, "cost": cost, "lambda": lam})
        if on_iteration is not None and not on_iteration(it, theta, cost, lam):
            reason = "stopped by the caller (early stopping)"
            break
        if previous - cost < tol * previous:
            reason = "converged"
            break
    return LMResult(theta, cost, len(history) - 1, reason, history)
