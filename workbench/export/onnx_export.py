"""``--target onnx``: the NARMAX one-step map and the GRU as ONNX graphs, built directly from
the weights with ``onnx.helper`` (no torch), checked with onnxruntime against the Python
model before the file is written.

NARMAX (double by default, ``--float`` for float32): the one-step map of
`narmax_kernels.step` — inputs ``x_exo`` (B, D−na) the normalised exogenous columns (a row of
`Lags.exogenous`), ``hist`` (B, na) the creep-free output lags newest first, ``z`` (B, nc)
the creep states; outputs ``y`` (B, 1) normalised, ``y_um`` (B, 1), ``hist_next``, ``z_next``.
Verified on the states a free run of the Python model visits over the record.

GRU (float32: onnxruntime's GRU kernel has no double): the whole model of `GruModel` — the
features (value, increment, |increment|, normalised), torch's GRU equations (ONNX's GRU with
``linear_before_reset = 1``, gates reordered z, r, h), the linear output and the
denormalisation — with its state in and out for streaming: inputs ``x`` (B, T) in the
input's unit, ``x_prev`` (B, 1) the sample before x[:, 0] (x[:, :1] at the start, as the
Python model), ``h0`` (1, B, H) (zeros at the start); outputs ``y`` (B, T), ``h_n`` (1, B, H).
Verified on a whole record against the float64 numba GRU.
"""

from __future__ import annotations

import json
import time

import numpy as np

from workbench.errors import ConfigError
from workbench.export.folder import staged

OPSET = 17
BOUNDS = {("narmax", "double"): 1e-9, ("narmax", "float"): 1e-4, ("gru", "float"): 1e-5}


def _h():
    try:
        import onnx
        from onnx import TensorProto, helper, numpy_helper
    except ImportError as exc:  # pragma: no cover - a dependency of the package
        raise ConfigError("--target onnx needs the onnx package (pip install onnx "
                          "onnxruntime)") from exc
    return onnx, TensorProto, helper, numpy_helper


class _Graph:
    """Nodes and constants of one graph, in one element type."""

    def __init__(self, dtype: str):
        self.onnx, self.TP, self.helper, self.nh = _h()
        self.np = np.float64 if dtype == "double" else np.float32
        self.elem = self.TP.DOUBLE if dtype == "double" else self.TP.FLOAT
        self.nodes, self.inits = [], []

    def const(self, name: str, value) -> str:
        self.inits.append(self.nh.from_array(np.asarray(value, dtype=self.np), name))
        return name

    def ints(self, name: str, value) -> str:
        self.inits.append(self.nh.from_array(np.asarray(value, dtype=np.int64), name))
        return name

    def op(self, kind: str, inputs: list[str], out: str, **attrs) -> str:
        self.nodes.append(self.helper.make_node(kind, inputs, [out], **attrs))
        return out

    def io(self, name: str, shape: list) -> object:
        return self.helper.make_tensor_value_info(name, self.elem, shape)

    def model(self, name: str, inputs: list, outputs: list, meta: dict):
        graph = self.helper.make_graph(self.nodes, name, inputs, outputs, self.inits)
        m = self.helper.make_model(graph, opset_imports=[self.helper.make_opsetid("", OPSET)],
                                   producer_name="workbench export")
        m.ir_version = 8
        for key, value in meta.items():
            entry = m.metadata_props.add()
            entry.key, entry.value = key, value if isinstance(value, str) else json.dumps(value)
        self.onnx.checker.check_model(m)
        return m


def _net(g: _Graph, x: str, W1, b1, W2, b2, tag: str) -> str:
    hidden = g.op("Tanh", [g.op("Add", [g.op("MatMul", [x, g.const(f"W1T{tag}", W1.T)],
                                                 f"a{tag}0"), g.const(f"b1{tag}", b1)],
                                         f"a{tag}")], f"h{tag}")
    return g.op("Add", [g.op("MatMul", [hidden, g.const(f"W2{tag}", W2[:, None])], f"o{tag}0"),
                        g.const(f"b2{tag}", [b2])], f"net{tag}")


def narmax_graph(model, dtype: str):
    """The one-step map of a NARMAX model (module docstring)."""
    H, D, na, A, skip, eq, static, oscale, ca = model.kernel_args()
    th = model.theta
    W1, b1 = th[:H * D].reshape(H, D), th[H * D:H * D + H]
    W2, b2, c = th[H * D + H:H * D + 2 * H], th[H * D + 2 * H], th[H * D + 2 * H + 1:]
    nc, g = ca.size, _Graph(dtype)
    if na < 1:
        raise ConfigError("ONNX export covers NARMAX models with na ≥ 1 output lags")
    x = g.op("Concat", [g.op("MatMul", ["hist", g.const("AT", A.T)], "lagc"), "x_exo"], "x",
             axis=1)
    out = _net(g, x, W1, b1, W2, b2, "")
    if eq:
        mask = np.zeros(D)
        mask[list(static)] = 1.0
        out = g.op("Sub", [out, _net(g, g.op("Mul", [x, g.const("rest_mask", mask)], "xr"),
                                     W1, b1, W2, b2, "r")], "out")
    h0 = g.op("Slice", ["hist", g.ints("s0", [0]), g.ints("s1", [1]), g.ints("ax1", [1])],
              "hist0")
    ync = g.op("Add", [g.op("Mul", [out, g.const("oscale", [oscale])], "so"),
                       g.op("Mul", [h0, g.const("skip", [skip])], "sk")], "ync")
    outputs, y = [], ync
    if nc:
        zn = g.op("Add", [g.op("Mul", ["z", g.const("ca", ca)], "za"),
                          g.op("Mul", [ync, g.const("one_ca", 1.0 - ca)], "zb")], "z_next")
        y = g.op("Add", [ync, g.op("MatMul", [zn, g.const("c", c[:, None])], "cz")], "y")
        outputs.append(g.io("z_next", ["B", nc]))
    else:
        y = g.op("Identity", [ync], "y")
    s = model.scales
    g.op("Add", [g.op("Mul", [y, g.const("y_std", [s.y_std])], "ys"),
                 g.const("y_mean", [s.y_mean])], "y_um")
    if na > 1:
        tail = g.op("Slice", ["hist", g.ints("t0", [0]), g.ints("t1", [na - 1]),
                              g.ints("ax1b", [1])], "hist_tail")
        g.op("Concat", [ync, tail], "hist_next", axis=1)
    else:
        g.op("Identity", [ync], "hist_next")
    inputs = [g.io("x_exo", ["B", D - na]), g.io("hist", ["B", na])] + \
        ([g.io("z", ["B", nc])] if nc else [])
    outputs = [g.io("y", ["B", 1]), g.io("y_um", ["B", 1]), g.io("hist_next", ["B", na])] + \
        outputs
    meta = {"workbench.family": "narmax", "workbench.scales": model.scales.as_dict(),
            "workbench.config": {**model.describe()["config"]}, "workbench.rate_hz":
            str(model.rate_hz), "workbench.doc": __doc__}
    return g.model("narmax_one_step", inputs, outputs, meta)


def gru_graph(model):
    """The whole GRU model, float32, with its state (module docstring)."""
    g, w, s = _Graph("float"), model.weights, model.scales
    H = model.config.hidden
    prev = g.op("Concat", ["x_prev", g.op("Slice", ["x", g.ints("z0", [0]), g.ints("m1", [-1]),
                                                     g.ints("ax", [1])], "x_head")], "prev",
                axis=1)
    xn = g.op("Div", [g.op("Sub", ["x", g.const("x_mean", [s.x_mean])], "xc"),
                      g.const("x_std", [s.x_std])], "xn")
    d = g.op("Div", [g.op("Sub", ["x", prev], "dx"), g.const("dx_std", [s.dx_std])], "d")
    feats = [g.op("Unsqueeze", [v, g.ints(f"u{i}", [2])], f"f{i}")
             for i, v in enumerate((xn, d, g.op("Abs", [d], "ad")))]
    seq = g.op("Transpose", [g.op("Concat", feats, "feat", axis=2)], "seq", perm=[1, 0, 2])
    order = np.r_[np.arange(H, 2 * H), np.arange(H), np.arange(2 * H, 3 * H)]  # rzn -> zrh
    W = g.const("W", w["gru.weight_ih_l0"][order][None])
    R = g.const("R", w["gru.weight_hh_l0"][order][None])
    B = g.const("B", np.concatenate([w["gru.bias_ih_l0"][order],
                                     w["gru.bias_hh_l0"][order]])[None])
    g.nodes.append(g.helper.make_node("GRU", [seq, W, R, B, "", "h0"], ["Y", "h_n"],
                                      hidden_size=H, linear_before_reset=1))
    hs = g.op("Transpose", [g.op("Squeeze", ["Y", g.ints("one", [1])], "Ys")], "hs",
              perm=[1, 0, 2])
    out = g.op("Add", [g.op("MatMul", [hs, g.const("fcT", w["fc.weight"].T)], "fo"),
                       g.const("fc_b", w["fc.bias"])], "fcb")
    yn = g.op("Squeeze", [out, g.ints("two", [2])], "yn")
    g.op("Add", [g.op("Mul", [yn, g.const("y_std", [s.y_std])], "ysd"),
                 g.const("y_mean", [s.y_mean])], "y")
    inputs = [g.io("x", ["B", "T"]), g.io("x_prev", ["B", 1]), g.io("h0", [1, "B", H])]
    outputs = [g.io("y", ["B", "T"]), g.io("h_n", [1, "B", H])]
    meta = {"workbench.family": "gru", "workbench.scales": s.__dict__,
            "workbench.config": {"hidden": H, "inverse": model.config.inverse,
                                 "roles": list(model.config.roles)},
            "workbench.rate_hz": str(model.rate_hz), "workbench.doc": __doc__}
    return g.model("gru", inputs, outputs, meta)


def _session(m):
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    return ort.InferenceSession(m.SerializeToString(), opts, providers=["CPUExecutionProvider"])


def verify_narmax(model, m, u: np.ndarray, y_first: np.ndarray, dtype: str) -> dict:
    """ONNX against `narmax_kernels.step` on every state the Python free run visits."""
    from workbench.models import narmax_kernels as NK

    H, D, na, A, skip, eq, static, oscale, ca = model.kernel_args()
    s = model.scales
    X = model.lags.exogenous(u, s)
    hist = (np.full(na, (y_first[0] - s.y_mean) / s.y_std))
    total = 1.0 + float(np.sum(model.creep_gains))
    z = np.full(ca.size, hist[0] / total)
    hist = hist - float(np.dot(model.creep_gains, z))
    scratch = (np.empty(D), np.zeros(D), np.empty(H), np.empty(H), np.empty(H),
               np.empty(H))
    n = u.size
    states = {"hist": np.empty((n, na)), "z": np.empty((n, ca.size)), "y": np.empty(n)}
    for k in range(n):
        states["hist"][k], states["z"][k] = hist, z
        states["y"][k] = NK.step(model.theta, H, D, na, A, skip, eq, static, oscale, ca, X[k],
                                 hist, z, *scratch)
    feed = {"x_exo": X, "hist": states["hist"]} | ({"z": states["z"]} if ca.size else {})
    npt = np.float64 if dtype == "double" else np.float32
    got = _session(m).run(["y_um"], {k: v.astype(npt) for k, v in feed.items()})[0][:, 0]
    return _agreement(states["y"] * s.y_std + s.y_mean, got.astype(np.float64),
                      BOUNDS[("narmax", dtype)])


def verify_gru(model, m, x: np.ndarray) -> dict:
    """ONNX (float32) against the numba GRU (float64) over the whole record, in one call."""
    python = model.simulate(x)
    xs = x.astype(np.float32)[None]
    got = _session(m).run(["y"], {"x": xs, "x_prev": xs[:, :1],
                                  "h0": np.zeros((1, 1, model.config.hidden), np.float32)})[0]
    return _agreement(python, got[0].astype(np.float64), BOUNDS[("gru", "float")])


def _agreement(python: np.ndarray, got: np.ndarray, bound: float) -> dict:
    diff = np.abs(got - python)
    worst = float(diff.max())
    return {"steps": int(python.size), "max_abs_diff": worst,
            "max_rel_diff": worst / (float(np.abs(python).max()) or 1.0), "bound": bound,
            "bound_on": "max_abs_diff", "passed": bool(worst <= bound),
            "worst_step": int(np.argmax(diff))}


def export_onnx(model, cfg) -> dict:
    from workbench.export.verify import VerificationFailed
    from workbench.provenance import sha256_file, stamp

    family = getattr(model, "family", "?")
    if family not in ("narmax", "gru"):
        raise ConfigError(f"{cfg.model} is a {family} model; --target onnx exports narmax and "
                          "gru models")
    started = time.perf_counter()
    x, y_first, source = _record(model, cfg)
    if family == "narmax":
        m = narmax_graph(model, cfg.precision)
        result = verify_narmax(model, m, x, y_first, cfg.precision)
    else:
        m = gru_graph(model)
        result = verify_gru(model, m, x)
    result["source"] = source
    if not result["passed"]:
        raise VerificationFailed(
            f"the ONNX {family} model disagrees with the Python one by {result['max_abs_diff']:.3g}"
            f" (bound {result['bound']:g}, worst at step {result['worst_step']}); nothing "
            "was written")
    with staged(cfg.out, force=cfg.force) as tmp:
        path = tmp / cfg.out.name
        path.write_bytes(m.SerializeToString())
        digest = sha256_file(path)
    return {"format": "workbench-export/1", "target": "onnx", "top": family,
            "title": f"{family} model {cfg.model.name} as ONNX (opset {OPSET})",
            "precision": "float" if family == "gru" else cfg.precision, "out": str(cfg.out),
            "sha256": digest, "verified": result, "seconds": time.perf_counter() - started,
            **stamp()}


def _record(model, cfg) -> tuple[np.ndarray, np.ndarray, dict]:
    """The input the export is checked on: a logged session's input column, or a seeded
    1–200 Hz multisine over the input's mean ± std."""
    from workbench.excitation import Range, make_excitation, prepare

    inp = model.config.roles[0]
    rate = float(model.rate_hz)
    if cfg.log is not None:
        from workbench.logs import read_log
        from workbench.provenance import sha256_file

        frame = read_log(cfg.log).frame()
        if inp not in frame.columns or "displacement" not in frame.columns:
            raise ConfigError(f"{cfg.log} has no {inp} column to check the model on")
        x = frame[inp].to_numpy()[:cfg.steps].astype(np.float64)
        y = frame["displacement"].to_numpy()[:cfg.steps].astype(np.float64)
        return x, y, {"kind": "log", "path": str(cfg.log), "sha256": sha256_file(cfg.log)}
    s = model.scales
    mean, std = (s.u_mean, s.u_std) if model.family == "narmax" else (s.x_mean, s.x_std)
    band = (1.0, min(200.0, rate / 10))
    e = prepare(make_excitation("multisine", band_hz=band), limits=Range(mean - std, mean + std),
                rate_hz=rate, duration_s=cfg.steps / rate, seed=1, plant="the model's input")
    x = e.render(rate_hz=rate, duration_s=cfg.steps / rate, seed=1)
    y = np.full(x.size, s.y_mean)
    return x, y, {"kind": "excitation", "steps": int(x.size), "description":
                  f"a {band[0]:g}–{band[1]:g} Hz multisine over the {inp}'s mean ± std (seed 1)"}
