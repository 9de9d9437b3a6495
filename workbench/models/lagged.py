"""MLPs on lag windows: the multi-step NARMAX and the MFNN2 feedforward of `000_…`.

One tanh hidden layer, linear outputs (`000_…` eq. 4: Ŷ = Wᵒ σ(Wʰ X + Bʰ) + Bᵒ), on a row of
features computed from a lag window of the record (`workbench.datasets.lagged`). Targets are
increments over a base term (y(k+i) − y(k) for the multi-step predictor, u(k+1) − u(k) for the
feedforward), each scaled to unit variance: predicting y(k+1) outright would spend the tanh
layer on passing y(k) through.

Two forms of the row (``LaggedConfig.form``):

- ``raw``: the window's values themselves, each normalised by its mean and std — eq. 4 on
  eq. 2's inputs exactly (MFNN2, and multi-step models made before the increment form).
- ``increment`` (the multi-step default): the NARMAX's hysteretic coordinates
  (`workbench.models.features`) over the same window, ``[y(k), Δy(k) … Δy(k−na+2),
  u(k−nk), Δu(k−nk+np) … Δu(k−nk−nb+1), |Δu|(…)]``, increments scaled by their RMS (not
  centred), and the output ``net(x) − net(x_rest)`` with x_rest the row whose increments all
  vanish. Why: rate-independent hysteresis is non-smooth in the input increment (β|Δu|h in
  Bouc–Wen), which a tanh net represents only if |Δu| is an input; consecutive lags of a slow
  signal are nearly equal, so raw lags are ill-conditioned; and every constant (u, y) inside a
  loop is an equilibrium, which the vanishing increment guarantees.

Every feature is a signed difference of at most two window values, possibly taken in absolute
value (`FeatureMap`), so the numba forward pass and its exact Jacobian
(`workbench.control.multistep_kernels`), the free run and the vectorised training rows all
read the same three index arrays.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numba
import numpy as np

from workbench.datasets.terms import lagged
from workbench.errors import ConfigError

FORMS = ("raw", "increment")


@dataclass(frozen=True)
class FeatureMap:
    """Feature m of a row = ±(raw[pos[m]] − raw[neg[m]]) (neg = −1: raw[pos[m]] alone), in
    absolute value where ``absolute[m]``; ``static[m]`` marks the levels an equilibrium keeps
    (the rest vanish in x_rest). Shapes: (width,) each."""

    pos: np.ndarray
    neg: np.ndarray
    absolute: np.ndarray
    static: np.ndarray

    @property
    def width(self) -> int:
        return int(self.pos.size)

    def apply(self, raw: np.ndarray) -> np.ndarray:
        """Shape: raw (n, len(terms)) -> (n, width), unnormalised."""
        out = raw[:, self.pos].copy()
        has = self.neg >= 0
        out[:, has] -= raw[:, self.neg[has]]
        out[:, self.absolute] = np.abs(out[:, self.absolute])
        return out


@dataclass(frozen=True)
class LaggedConfig:
    """The lag window, targets and form of a lag-window MLP (multi-step NARMAX or MFNN2).
    ``terms`` and ``targets`` are (column, lag) pairs, lag in samples (< 0 a lead); targets
    are increments over ``base``; ``hidden`` tanh units; ``form`` ``raw`` or ``increment``."""

    kind: str  # "multistep" | "feedforward"
    terms: tuple[tuple[str, int], ...]  # the window: (column, lag); lag < 0 is a lead
    targets: tuple[tuple[str, int], ...]
    base: tuple[str, int]  # targets are increments over this term
    hidden: int = 10
    meta: dict = field(default_factory=dict)  # na, nb, horizon, nk… as resolved
    form: str = "raw"

    def __post_init__(self) -> None:
        if self.form not in FORMS:
            raise ConfigError(f"lagged model form is one of {', '.join(FORMS)}, got "
                              f"{self.form!r}")

    @property
    def roles(self) -> tuple[str, str]:
        out = self.targets[0][0]
        inputs = [c for c, _ in self.terms if c != out]
        return (inputs[0] if inputs else out), out

    @property
    def span(self) -> int:
        return max(max(lag for _, lag in self.terms), 0)

    @property
    def equilibrium(self) -> bool:
        """The output vanishes with every increment (increment form)."""
        return self.form == "increment"

    def feature_map(self) -> FeatureMap:
        index = {t: i for i, t in enumerate(self.terms)}
        d = len(self.terms)
        if self.form == "raw":
            return FeatureMap(np.arange(d, dtype=np.int64), np.full(d, -1, dtype=np.int64),
                              np.zeros(d, dtype=bool), np.ones(d, dtype=bool))
        out_col, in_col = self.targets[0][0], self.roles[0]
        y_lags = sorted(lag for c, lag in self.terms if c == out_col)
        u_lags = sorted(lag for c, lag in self.terms if c == in_col)
        nk = int(self.meta.get("nk", 0))
        pos, neg, absolute, static = [index[(out_col, 0)]], [-1], [False], [True]
        for a, b in zip(y_lags[:-1], y_lags[1:]):
            pos.append(index[(out_col, a)]), neg.append(index[(out_col, b)])
        pos.append(index[(in_col, nk)]), neg.append(-1)
        diffs = [(index[(in_col, a)], index[(in_col, b)]) for a, b in zip(u_lags[:-1], u_lags[1:])]
        pos += [a for a, _ in diffs] * 2
        neg += [b for _, b in diffs] * 2
        n_dy, n_du = len(y_lags) - 1, len(diffs)
        absolute += [False] * (n_dy + 1 + n_du) + [True] * n_du
        static += [False] * n_dy + [True] + [False] * (2 * n_du)
        return FeatureMap(np.array(pos, dtype=np.int64), np.array(neg, dtype=np.int64),
                          np.array(absolute), np.array(static))

    @property
    def width(self) -> int:
        return self.feature_map().width

    def causal_masks(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(W1 mask (hidden, width), W2 mask (n_targets, hidden)) of a multi-step model, or None.

        Output i (y(k+i)) can only respond to commands up to u(k+i−nk). The hidden layer is
        split into n_targets groups; group g sees the features causal for output g, and
        output i reads groups 1 … i — still one network call for the whole horizon (eq. 4
        with structural zeros in Wʰ and Wᵒ). Without it the net, fitted to a smooth excitation
        whose neighbouring commands are nearly collinear, spreads each output's response
        over commands that come after it and under-weights the one that moves it (on
        `selfsensing250`: ∂ŷ(k+1)/∂u(k+1) 0.02 µm/V where the stage has none, and
        ∂ŷ(k+1)/∂u(k) 0.09 against the stage's 0.2) — right predictions with the wrong
        sensitivities, which are what the controller steers by."""
        if self.kind != "multistep":
            return None
        nk, nt = int(self.meta.get("nk") or 0), len(self.targets)
        fm = self.feature_map()
        lags = np.array([lag if col == "command" else 10**6 for col, lag in self.terms])
        newest = np.minimum(lags[fm.pos], np.where(fm.neg >= 0, lags[fm.neg], 10**6))
        sizes = [self.hidden // nt + (1 if g < self.hidden % nt else 0) for g in range(nt)]
        group = np.repeat(np.arange(nt), sizes)
        w1 = newest[None, :] >= nk - (group[:, None] + 1)
        w2 = group[None, :] <= np.arange(nt)[:, None]
        return w1, w2


def multistep_config(*, na: int, nb: int, horizon: int, nk: int | None = None,
                     hidden: int = 10, form: str = "increment") -> LaggedConfig:
    """`000_…` eq. 2: y(k+1) … y(k+np) from y(k) … y(k−na+1) and the commands
    u(k+np−nk) … u(k−nk−nb) (the presumed future ones included), np = ``horizon``.

    ``nk`` is the reading's latency in samples: y(k) responds to u(k−nk) and earlier, so the
    decisions u(k+1) … u(k+np−nk) are the ones the horizon sees. ``None``: identified from the
    training record (`workbench.training.lagged_fit.resolve`); until then the window is laid
    out for nk = 0 and ``meta["nk"]`` is None."""
    given = nk
    nk = 0 if nk is None else nk
    if na < 1 or nb < 0 or horizon < 1 or nk < 0 or nk >= horizon:
        raise ConfigError(f"multistep needs na ≥ 1, nb ≥ 0, 0 ≤ nk < horizon (got na={na}, "
                          f"nb={nb}, nk={nk}, horizon={horizon})")
    terms = [("displacement", i) for i in range(na)]
    terms += [("command", lag) for lag in range(nk - horizon, nk + nb + 1)]
    targets = [("displacement", -h) for h in range(1, horizon + 1)]
    return LaggedConfig("multistep", tuple(terms), tuple(targets), ("displacement", 0), hidden,
                        {"na": na, "nb": nb, "horizon": horizon, "nk": given}, form)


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
    """A trained lag-window MLP. ``x_mean``/``x_std`` normalise the features (width,),
    ``t_std`` scales each target increment (n_targets,)."""

    config: LaggedConfig
    x_mean: np.ndarray
    x_std: np.ndarray
    t_std: np.ndarray
    W1: np.ndarray = field(repr=False)
    b1: np.ndarray = field(repr=False)
    W2: np.ndarray = field(repr=False)
    b2: np.ndarray = field(repr=False)
    rate_hz: float = 0.0

    @property
    def family(self) -> str:
        return self.config.kind

    def kernel_net(self) -> tuple:
        """The network as the numba kernels take it: (W1, b1, W2, b2, t_std, x_mean, x_std,
        lags, is_y, pos, neg, absolute, static, equilibrium)."""
        c, fm = self.config, self.config.feature_map()
        fed_back = c.targets[0][0]
        lags = np.array([lag for _, lag in c.terms], dtype=np.int64)
        is_y = np.array([col == fed_back for col, _ in c.terms])
        arrays = (self.W1, self.b1, self.W2, self.b2, self.t_std, self.x_mean, self.x_std)
        return (*(np.ascontiguousarray(a, dtype=np.float64) for a in arrays), lags, is_y,
                fm.pos, fm.neg, fm.absolute, fm.static, c.equilibrium)

    def normalised(self, raw: np.ndarray) -> np.ndarray:
        """Shape: raw window rows (n, len(terms)) -> normalised features (n, width)."""
        return (self.config.feature_map().apply(raw) - self.x_mean) / self.x_std

    def rows(self, segment: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """(normalised features, normalised targets) of every complete row."""
        terms = list(self.config.targets) + [self.config.base] + list(self.config.terms)
        r = lagged(segment, terms)
        nt = len(self.config.targets)
        target = (r[:, :nt] - r[:, nt:nt + 1]) / self.t_std
        return self.normalised(r[:, nt + 1:]), target

    def forward(self, X: np.ndarray) -> np.ndarray:
        """Shape: normalised rows (n, width) -> (n, n_targets) in the record's units, as
        increments over the base term."""
        out = np.tanh(X @ self.W1.T + self.b1) @ self.W2.T + self.b2
        if self.config.equilibrium:
            rest = np.where(self.config.feature_map().static, X, -self.x_mean / self.x_std)
            out -= np.tanh(rest @ self.W1.T + self.b1) @ self.W2.T + self.b2
        return out * self.t_std

    def simulate(self, u: np.ndarray, *, y_init: np.ndarray) -> np.ndarray:
        """Free run: each step's first output is fed back.

        Parameters
        ----------
        u : ndarray, shape (n,)
            The input column: a multi-step predictor's commands [V] (the presumed future is
            the record's own, held after its end); a feedforward model's reference
            displacement [µm], whose own commands are then fed back.
        y_init : ndarray, shape (≥ span + 1,)
            The fed-back column's first measured values.

        Returns
        -------
        ndarray, shape (n,)
            The fed-back column, simulated.
        """
        net = self.kernel_net()
        span = self.config.span
        y = np.empty(u.size)
        y[:span + 1] = np.asarray(y_init[:span + 1], dtype=np.float64)
        return _free_run(*net, np.ascontiguousarray(u, dtype=np.float64), y, span)

    def predict(self, u: np.ndarray, y: np.ndarray, *, steps_ahead: int = 1) -> np.ndarray:
        """From measured history: a multistep model's y(k+s) (s = steps_ahead ≤ horizon);
        a feedforward model's command u(k+1) for the measured y(k+1) as the reference.

        Parameters
        ----------
        u, y : ndarray, shape (n,)
            The record's command [V] and displacement [µm].
        steps_ahead : int
            s, at most the horizon (a multistep model; 1 otherwise).

        Returns
        -------
        ndarray, shape (n,)
            The predicted column; its first span + s samples are the base column's own.
        """
        inp, out = self.config.roles
        seg = {inp: np.asarray(u, float), out: np.asarray(y, float)}
        X, _ = self.rows(seg)
        inc = self.forward(X)
        s = min(steps_ahead, inc.shape[1])
        first = self.config.span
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
def row_features(lags, is_y, pos, neg, absolute, x_mean, x_std, values_y, values_u, k, x):
    """x ← the normalised features of the row at index ``k`` of the columns ``values_y``
    (the fed-back one) and ``values_u``; indices past the end hold the last value."""
    n = values_u.size
    raw = np.empty(lags.size)
    for t in range(lags.size):
        i = min(k - lags[t], n - 1)
        raw[t] = values_y[i] if is_y[t] else values_u[i]
    for m in range(pos.size):
        v = raw[pos[m]]
        if neg[m] >= 0:
            v -= raw[neg[m]]
        if absolute[m]:
            v = abs(v)
        x[m] = (v - x_mean[m]) / x_std[m]


@numba.njit(cache=True)
def _free_run(W1, b1, W2, b2, t_std, x_mean, x_std, lags, is_y, pos, neg, absolute, static,
              equilibrium, u, y, span):
    d, n = pos.size, u.size
    x = np.empty(d)
    for k in range(span, n - 1):
        row_features(lags, is_y, pos, neg, absolute, x_mean, x_std, y, u, k, x)
        acc = 0.0 if equilibrium else b2[0]
        for j in range(W1.shape[0]):
            a = b1[j]
            s = b1[j]
            for m in range(d):
                a += W1[j, m] * x[m]
                s += W1[j, m] * (x[m] if static[m] else -x_mean[m] / x_std[m])
            acc += W2[0, j] * np.tanh(a)
            if equilibrium:
                acc -= W2[0, j] * np.tanh(s)
        y[k + 1] = y[k] + acc * t_std[0]
    return y
