"""State-space neural model of the subspace-encoder method (SUBNET: Beintema, Tóth & Schoukens,
"Nonlinear state-space identification using deep encoder networks", L4DC 2021; "Deep subspace
encoders for nonlinear system identification", Automatica 2023).

In normalised units (ū = (u − u_mean)/u_std, ȳ likewise)::

    x_k     = ψ(ū_{k−nb} … ū_{k−1}, ȳ_{k−na} … ȳ_{k−1})     encoder: the state from the past
    x_{k+1} = f(x_k, ū_k)                                    state transition
    ȳ_k     = h(x_k)                                         output map

each of ψ, f, h a one-hidden-layer tanh MLP plus a linear bypass
(``L z + W₂ tanh(W₁ z + b₁) + b₂``), as in the papers' networks. This module is the torch-free
runtime (numpy and numba only): loading and running an ``ss`` model never imports torch.
Training lives in `workbench.training.ss_fit`.

A free run uses the record's first ``span = max(na, nb)`` measured samples as the encoder's
past window, then only the inputs; those samples are returned as measured and not scored.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numba
import numpy as np

from workbench.errors import ConfigError

NETS = ("enc", "f", "h")
LAYERS = ("W1", "b1", "W2", "b2", "L")  # L: the linear bypass (no bias: b2 carries it)


@dataclass(frozen=True)
class SsConfig:
    """Structure: state size, encoder window, hidden neurons of ψ, f and h."""

    nx: int = 4
    na: int = 10
    nb: int = 10
    hidden: int = 32  # f's hidden layer
    encoder_hidden: int = 32
    output_hidden: int = 16
    input: str = "command"
    output: str = "displacement"

    def __post_init__(self) -> None:
        for name in ("nx", "na", "nb", "hidden", "encoder_hidden", "output_hidden"):
            least = 0 if name == "output_hidden" else 1  # 0: a linear output map
            if not (isinstance(getattr(self, name), int) and getattr(self, name) >= least):
                raise ConfigError(f"ss: {name.replace('_', '-')} must be an integer ≥ {least}, "
                                  f"got {getattr(self, name)!r}")
        if max(self.na, self.nb) > 512:
            raise ConfigError(f"ss: an encoder window of {max(self.na, self.nb)} samples is "
                              "beyond 512; choose --na/--nb of tens of samples")

    @property
    def roles(self) -> tuple[str, str]:
        """(input column, output column)."""
        return self.input, self.output

    @property
    def span(self) -> int:
        """Samples the encoder reads before the first simulated one."""
        return max(self.na, self.nb)

    def shapes(self) -> dict[str, tuple[int, ...]]:
        """Every weight's shape, by ``net.layer`` name."""
        n_enc = self.na + self.nb
        dims = {"enc": (n_enc, self.encoder_hidden, self.nx), "f": (self.nx + 1, self.hidden,
                                                                     self.nx),
                "h": (self.nx, self.output_hidden, 1)}
        out = {}
        for net, (n_in, n_h, n_out) in dims.items():
            out.update({f"{net}.W1": (n_h, n_in), f"{net}.b1": (n_h,), f"{net}.W2": (n_out, n_h),
                        f"{net}.b2": (n_out,), f"{net}.L": (n_out, n_in)})
        return out


@dataclass(frozen=True)
class SsScales:
    """Normalisation ū = (u − u_mean)/u_std, ȳ = (y − y_mean)/y_std; means and standard
    deviations in the input's and output's units (V, µm)."""

    u_mean: float
    u_std: float
    y_mean: float
    y_std: float

    @classmethod
    def fit(cls, u: np.ndarray, y: np.ndarray) -> SsScales:
        """Means and standard deviations of the training record.

        Parameters
        ----------
        u : ndarray, shape (n,)
            Commands in the record's input unit (V for ``command``).
        y : ndarray, shape (n,)
            Measured outputs in the record's output unit (µm for ``displacement``).
        """
        values = (float(u.mean()), float(u.std()), float(y.mean()), float(y.std()))
        if not (values[1] > 0 and values[3] > 0):
            raise ConfigError("the training data's input or output does not vary; a "
                              "state-space model cannot be identified from it")
        return cls(*values)


FAST = {"contract", "reassoc", "arcp"}  # fused multiply-adds; no assumption about inf or NaN


_SHIFTER = 6755399441055744.0  # 1.5·2⁵²: x + it rounds x to an integer held in the low bits
_SHIFTER_BITS = np.int64(0x4338000000000000)  # its bit pattern


@numba.njit(cache=True, fastmath={"contract"}, error_model="numpy")  # no reassociation:
# it would cancel _SHIFTER; numpy's error model: no zero-division branch to block vectorising
def _tanh_inplace(h, work, bits):
    """h ← tanh(h) = 1 − 2/(e^{2h} + 1), |h| clipped to 20 (tanh(20) rounds to 1); ``work``
    is float64 scratch of h's size and ``bits`` its int64 view. e^x = 2^k e^r with k the
    integer nearest x/ln 2 and |r| ≤ ln 2/2, e^r by its Taylor series to r¹³ (remainder
    < 1e-17) and 2^k written into the exponent bits: loops of plain arithmetic the compiler
    can vectorise, where libm's exp is a call per neuron. Exact to rounding (3e-16 absolute
    against numpy's tanh over ±25)."""
    for i in range(h.size):
        x = 2.0 * min(max(h[i], -20.0), 20.0)
        t = x * 1.4426950408889634 + _SHIFTER  # x·log2(e), rounded to an integer k
        work[i] = t
        r = x - (t - _SHIFTER) * 0.6931471805599453
        p = 1.6059043836821613e-10  # 1/13!: Taylor coefficients, Horner order
        p = p * r + 2.08767569878681e-09
        p = p * r + 2.505210838544172e-08
        p = p * r + 2.755731922398589e-07
        p = p * r + 2.7557319223985893e-06
        p = p * r + 2.48015873015873e-05
        p = p * r + 0.0001984126984126984
        p = p * r + 0.001388888888888889
        p = p * r + 0.008333333333333333
        p = p * r + 0.041666666666666664
        p = p * r + 0.16666666666666666
        p = p * r + 0.5
        p = p * r + 1.0
        p = p * r + 1.0
        h[i] = p
    for i in range(h.size):
        bits[i] = (bits[i] - _SHIFTER_BITS + 1023) << 52  # 2^k: k + bias in the exponent
    for i in range(h.size):
        h[i] = 1.0 - 2.0 / (h[i] * work[i] + 1.0)


@numba.njit(cache=True, fastmath=FAST, error_model="numpy")
def _states(W1t, b1, W2, b2, L, x0, u):
    """The state recursion x_{k+1} = f(x_k, ū_k) from x0 over normalised inputs u (n,) ->
    the states x_0 … x_{n−1}, shape (n, nx); f = L z + W2 tanh(W1 z + b1) + b2 on
    z = (x_k, ū_k), W1 given as the C-contiguous W1ᵀ so that the hidden layer accumulates a
    column at a time in vector loops.
    The network is written out here, not called as a function taking ``out``: on arrays this
    function allocated the compiler knows nothing aliases, and the recursion runs 1.8× faster
    than through such a call (in-process A/B, best of 9 runs of 300 k steps: 296 against
    526 ns a step, bit for bit the same states)."""
    nx, n, m = x0.size, u.size, b1.size
    X = np.empty((n, nx))
    z = np.empty(nx + 1)
    x = x0.copy()
    hid = np.empty(m)
    work = np.empty(m)
    bits = work.view(np.int64)
    for k in range(n):  # element loops: a slice assignment costs more than these few numbers
        for j in range(nx):
            X[k, j] = z[j] = x[j]
        z[nx] = u[k]
        for i in range(m):
            hid[i] = b1[i]
        for j in range(nx + 1):
            zj = z[j]
            for i in range(m):
                hid[i] += W1t[j, i] * zj
        _tanh_inplace(hid, work, bits)
        for i in range(nx):
            a = b2[i]
            for j in range(m):
                a += W2[i, j] * hid[j]
            for j in range(nx + 1):
                a += L[i, j] * z[j]
            x[i] = a
    return X


_OUTPUT_BLOCK = 128  # states per pass of the output map: 16 KB of hidden layer, 16 of scratch


@numba.njit(cache=True, fastmath=FAST, error_model="numpy")
def _outputs(W1t, b1, W2, b2, L, X, block):
    """The output map ȳ_k = h(x_k) of every state row of X (n, nx) -> (n,); h as f in
    `_states`, with one output. No output feeds the recursion, so the map runs over blocks of
    ``block`` states at a time: one tanh over the block's whole hidden layer instead of one per
    state, 1.9× faster than blocks of one (85 against 162 ns a state, flat from 16 to 2048)."""
    n, nx = X.shape
    m = b1.size
    hid = np.empty((block, m))
    work = np.empty(block * m)
    bits = work.view(np.int64)
    flat = hid.reshape(block * m)
    out = np.empty(n)
    for s in range(0, n, block):
        e = min(s + block, n)
        for b in range(e - s):
            for i in range(m):
                hid[b, i] = b1[i]
            for j in range(nx):
                xj = X[s + b, j]
                for i in range(m):
                    hid[b, i] += W1t[j, i] * xj
        _tanh_inplace(flat[: (e - s) * m], work, bits)
        for b in range(e - s):
            a = b2[0]
            for i in range(m):
                a += W2[0, i] * hid[b, i]
            for j in range(nx):
                a += L[0, j] * X[s + b, j]
            out[s + b] = a
    return out


def _transposed(w: dict[str, np.ndarray], net: str) -> list[np.ndarray]:
    """A net's layers in LAYERS order for `_states` and `_outputs`, W1 as a C-contiguous
    W1ᵀ."""
    return [np.ascontiguousarray(w[f"{net}.W1"].T), *(w[f"{net}.{p}"] for p in LAYERS[1:])]


def _tanh_mlp(w: dict[str, np.ndarray], net: str, Z: np.ndarray) -> np.ndarray:
    """Vectorised MLP. Shape: Z (m, n_in) -> (m, n_out)."""
    hidden = np.tanh(Z @ w[f"{net}.W1"].T + w[f"{net}.b1"])
    return Z @ w[f"{net}.L"].T + hidden @ w[f"{net}.W2"].T + w[f"{net}.b2"]


@dataclass
class SsModel:
    """Shape conventions: inputs u (n,) and outputs y (n,) in the record's units."""

    config: SsConfig
    scales: SsScales
    rate_hz: float
    weights: dict[str, np.ndarray] = field(repr=False)
    family: str = "ss"

    def __post_init__(self) -> None:
        shapes = self.config.shapes()
        missing = sorted(set(shapes) - set(self.weights))
        if missing:
            raise ConfigError(f"ss model: weights missing: {', '.join(missing)}")
        for name, shape in shapes.items():
            w = np.ascontiguousarray(self.weights[name], dtype=np.float64)
            if w.shape != shape:
                raise ConfigError(f"ss model: weight {name} has shape {w.shape}, the config "
                                  f"needs {shape}")
            self.weights[name] = w

    def _norm(self, u, y):
        s = self.scales
        return (np.asarray(u, dtype=np.float64) - s.u_mean) / s.u_std, \
            (np.asarray(y, dtype=np.float64) - s.y_mean) / s.y_std

    def _windows(self, un: np.ndarray, yn: np.ndarray, ends: np.ndarray) -> np.ndarray:
        """Encoder inputs for states at the indices ``ends``. Shape: (m, nb + na)."""
        c = self.config
        iu = ends[:, None] - np.arange(c.nb, 0, -1)[None, :]
        iy = ends[:, None] - np.arange(c.na, 0, -1)[None, :]
        return np.concatenate([un[iu], yn[iy]], axis=1)

    def encode(self, un: np.ndarray, yn: np.ndarray, k: int) -> np.ndarray:
        """The state x_k from the normalised past window ending at k − 1. Shape: (nx,)."""
        return _tanh_mlp(self.weights, "enc", self._windows(un, yn, np.array([k])))[0]

    def _check(self, u, y):
        n = self.config.span
        if y is None or np.size(y) < n or np.size(u) <= n:
            raise ConfigError(f"ss: the encoder needs the first {n} measured samples of the "
                              f"record and at least one more (the record has {np.size(u)}); "
                              "use a longer record or smaller --na/--nb")
        for name, values in (("input", np.asarray(u)), ("output", np.asarray(y)[:n])):
            bad = np.flatnonzero(~np.isfinite(values))
            if bad.size:
                raise ConfigError(f"ss: {name} sample {bad[0]} is not finite ({values[bad[0]]}); "
                                  "remove or repair that row of the record")

    def simulate(self, u: np.ndarray, *, y_init: np.ndarray | None = None) -> np.ndarray:
        """Free run: the state from the first ``span`` samples of (u, y_init), then u alone.

        Parameters
        ----------
        u : ndarray, shape (n,)
            Inputs in the record's unit (V), n > span.
        y_init : ndarray, shape (≥ span,)
            Measured outputs (µm) whose first ``span`` feed the encoder.

        Returns
        -------
        ndarray, shape (n,)
            Outputs in the record's unit; the first ``span`` are ``y_init``'s (measured).
        """
        self._check(u, y_init)
        n = self.config.span
        un, yn = self._norm(u, y_init[:n])
        w = self.weights
        x0 = self.encode(un, yn, n)
        states = _states(*_transposed(w, "f"), x0, np.ascontiguousarray(un[n:]))
        out = _outputs(*_transposed(w, "h"), states, _OUTPUT_BLOCK)
        y = np.empty(np.size(u))
        y[:n] = y_init[:n]
        y[n:] = out * self.scales.y_std + self.scales.y_mean
        return y

    def predict(self, u: np.ndarray, y: np.ndarray, *, steps_ahead: int = 1) -> np.ndarray:
        """One step ahead: ȳ_k = h(ψ(window ending at k − 1)) for every k ≥ span; earlier
        samples are returned as measured. Shape: (n,).

        Parameters
        ----------
        u : ndarray, shape (n,)
            Commands in the record's input unit (V for ``command``).
        y : ndarray, shape (n,)
            Measured outputs in the record's output unit (µm for ``displacement``).
        steps_ahead : int
            Must be 1.
        """
        self._check(u, y)
        if steps_ahead != 1:
            raise ConfigError("ss: only one-step prediction is offered (use simulate)")
        n = self.config.span
        un, yn = self._norm(u, y)
        X = _tanh_mlp(self.weights, "enc", self._windows(un, yn, np.arange(n, np.size(u))))
        out = np.array(y, dtype=np.float64, copy=True)
        out[n:] = _tanh_mlp(self.weights, "h", X)[:, 0] * self.scales.y_std + self.scales.y_mean
        return out

    def describe(self) -> dict:
        """JSON-ready summary: family, config, scales, rate (Hz), roles, weight shapes."""
        return {"family": self.family, "config": asdict(self.config),
                "scales": asdict(self.scales), "rate_hz": self.rate_hz,
                "inputs": [self.config.input], "output": self.config.output,
                "shapes": {k: list(v) for k, v in self.config.shapes().items()}}
