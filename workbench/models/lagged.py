"""MLPs on lag windows: the multi-step NARMAX and the MFNN2 feedforward of `000_…`.

One tanh hidden layer, linear outputs (`000_…` eq. 4: Ŷ = Wᵒ σ(Wʰ X + Bʰ) + Bᵒ), on a row of
lagged columns (`workbench.datasets.lagged`), every column normalised by its training
mean/std. Targets are increments over a base column (y(k+i) − y(k) for the multi-step
predictor, u(k+1) − u(k) for the feedforward), each scaled to unit variance: predicting
y(k+1) outright would spend the tanh layer on passing y(k) through.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numba
import numpy as np

from workbench.datasets.terms import lagged
from workbench.errors import ConfigError


@dataclass(frozen=True)
class LaggedConfig:
    kind: str  # "multistep" | "feedforward"
    terms: tuple[tuple[str, int], ...]  # regressors: (column, lag); lag < 0 is a lead
    targets: tuple[tuple[str, int], ...]
    base: tuple[str, int]  # targets are increments over this term
    hidden: int = 10
    meta: dict = field(default_factory=dict)  # na, nb, horizon… as the user gave them

    @property
    def roles(self) -> tuple[str, str]:
        out = self.targets[0][0]
        inputs = [c for c, _ in self.terms if c != out]
        return (inputs[0] if inputs else out), out

    @property
    def span(self) -> int:
        return max(max(lag for _, lag in self.terms), 0)


def multistep_config(*, na: int, nb: int, horizon: int, nk: int = 0, hidden: int = 10
                     ) -> LaggedConfig:
    """`000_…` eq. 2: y(k+1) … y(k+np) from y(k) … y(k−na+1) and the presumed commands
    u(k+np−nk) … u(k+1−nk−nb)."""
    if na < 1 or nb < 0 or horizon < 1:
        raise ConfigError(f"multistep needs na ≥ 1, nb ≥ 0, horizon ≥ 1 (got {na}, {nb}, "
                          f"{horizon})")
    terms = [("displacement", i) for i in range(na)]
    terms += [("command", nk - h) for h in range(horizon, -nb, -1)]
    targets = [("displacement", -h) for h in range(1, horizon + 1)]
    return LaggedConfig("multistep", tuple(terms), tuple(targets), ("displacement", 0), hidden,
                        {"na": na, "nb": nb, "horizon": horizon, "nk": nk})


def feedforward_config(*, ny: int = 3, nu: int = 2, hidden: int = 10) -> LaggedConfig:
    """MFNN2 (`000_…` Fig. 3): the command u(k+1) that brings y to r(k+1), from r(k+1),
    y(k) … y(k−ny+1) and u(k) … u(k−nu+1)."""
    if ny < 1 or nu < 1:
        raise ConfigError("feedforward needs ny ≥ 1 and nu ≥ 1")
    terms = [("displacement", -1)] + [("displacement", i) for i in range(ny)]
    terms += [("command", i) for i in range(nu)]
    return LaggedConfig("feedforward", tuple(terms), (("command", -1),), ("command", 0), hidden,
                        {"ny": ny, "nu": nu})


@dataclass
class LaggedModel:
    config: LaggedConfig
    x_mean: np.ndarray
    x_std: np.ndarray
    t_std: np.ndarray  # scale of each target increment
    W1: np.ndarray = field(repr=False)
    b1: np.ndarray = field(repr=False)
    W2: np.ndarray = field(repr=False)
    b2: np.ndarray = field(repr=False)
    rate_hz: float = 0.0

    @property
    def family(self) -> str:
        return self.config.kind

    def rows(self, segment: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """(normalised regressors, normalised targets) of every complete row."""
        terms = list(self.config.targets) + [self.config.base] + list(self.config.terms)
        r = lagged(segment, terms)
        nt = len(self.config.targets)
        target = (r[:, :nt] - r[:, nt:nt + 1]) / self.t_std
        return (r[:, nt + 1:] - self.x_mean) / self.x_std, target

    def forward(self, X: np.ndarray) -> np.ndarray:
        """Shape: normalised rows (n, d) -> (n, n_targets) in the record's units, as increments."""
        return (np.tanh(X @ self.W1.T + self.b1) @ self.W2.T + self.b2) * self.t_std

    def simulate(self, u: np.ndarray, *, y_init: np.ndarray) -> np.ndarray:
        """Free run: each step's first output is fed back. ``u`` is the input column (the
        commands of a multi-step predictor — the presumed future is the record's own, held
        after its end; the reference displacement of a feedforward model, whose own commands
        are then fed back), ``y_init`` the fed-back column's first measured values."""
        lags = np.array([lag for _, lag in self.config.terms], dtype=np.int64)
        fed_back = self.config.targets[0][0]
        is_y = np.array([c == fed_back for c, _ in self.config.terms])
        span = int(max(lags.max(), 0))
        y = np.empty(u.size)
        y[:span + 1] = np.asarray(y_init[:span + 1], dtype=np.float64)
        return _multistep_run(self.W1, self.b1, self.W2[0], float(self.b2[0]),
                              float(self.t_std[0]), self.x_mean, self.x_std, lags, is_y,
                              np.ascontiguousarray(u, dtype=np.float64), y, span)

    def predict(self, u: np.ndarray, y: np.ndarray, *, steps_ahead: int = 1) -> np.ndarray:
        """From measured history: a multistep model's y(k+s) (s = steps_ahead ≤ horizon);
        a feedforward model's command u(k+1) for the measured y(k+1) as the reference."""
        inp, out = self.config.roles
        seg = {inp: np.asarray(u, float), out: np.asarray(y, float)}
        X, _ = self.rows(seg)
        inc = self.forward(X)
        s = min(steps_ahead, inc.shape[1])
        first = max(max(lag for _, lag in self.config.terms), 0)
        base = seg[self.config.base[0]]
        pred = base.copy()
        k = first + np.arange(X.shape[0])
        pred[k + s] = base[k] + inc[:, s - 1]
        return pred

    def describe(self) -> dict:
        c = self.config
        return {"family": self.family, "config": {**asdict(c), "terms": [list(t) for t in c.terms],
                                                  "targets": [list(t) for t in c.targets]},
                "x_mean": self.x_mean.tolist(), "x_std": self.x_std.tolist(),
                "t_std": self.t_std.tolist(), "rate_hz": self.rate_hz}


@numba.njit(cache=True)
def _multistep_run(W1, b1, w2, b2, t_std, x_mean, x_std, lags, is_y, u, y, span):
    d, n = lags.size, u.size
    x = np.empty(d)
    for k in range(span, n - 1):
        for m in range(d):
            i = min(k - lags[m], n - 1)
            x[m] = ((y[i] if is_y[m] else u[i]) - x_mean[m]) / x_std[m]
        acc = b2
        for j in range(W1.shape[0]):
            a = b1[j]
            for m in range(d):
                a += W1[j, m] * x[m]
            acc += w2[j] * np.tanh(a)
        y[k + 1] = y[k] + acc * t_std
    return y
