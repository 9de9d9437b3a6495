"""``--target npz|mat``: a model's weights with its scalings and lags, for MATLAB/Simulink users
and anyone re-implementing the model.

One flat set of named variables (``load('model.mat')`` in MATLAB, ``np.load`` in numpy), the
same in both formats, plus ``doc``: the recursion spelled out with those names. Before the file
is written, it is read back and that recursion — `narmax_from_fields` / `gru_from_fields`,
which use nothing but the file's variables — is run over the verification record and compared
with the Python model: the documentation is checked, not just the numbers.
"""

from __future__ import annotations

import time

import numpy as np

from workbench.errors import ConfigError
from workbench.export.folder import staged

BOUND = 1e-9  # relative: the same double arithmetic in another order

NARMAX_DOC = """NARMAX model (workbench). Normalise: un = (u - u_mean)/u_std,
yn = (y - y_mean)/y_std. Exogenous columns x_exo(k) for form 'hysteretic': [un(k-nk), d(k-nk) ... d(k-nk-nb+1),
|d(k-nk)| ... |d(k-nk-nb+1)|] with d(k) = (un(k) - un(k-1))*u_std/du_std; 'increment': the same
without the |d| columns; 'paper': [un(k-nk) ... un(k-nk-nb)]. Commands before the record
repeat its first. State: hist (na, newest first), the creep-free outputs y_nc, and z (nc),
the creep states. One step: x = [A*hist; x_exo]; net(v) = W2'*tanh(W1*v + b1) + b2;
out = net(x) - eq*net(xr) where xr keeps x's entries at static_columns (0-based) and zeros
the rest; y_nc = oscale*out + skip*hist(1); z = creep_poles.*z + (1 - creep_poles)*y_nc;
yn(k) = y_nc + creep_gains'*z; hist = [y_nc; hist(1:end-1)]; y = yn*y_std + y_mean.
Start from na measured samples y(0..na-1): yn = normalised; the creep states start at
yn(0)/(1 + sum(creep_gains)) and follow z = a.*z + (1-a)*y_nc with
y_nc = (yn - sum(c.*a.*z))/(1 + sum(c.*(1-a))) for each sample; hist(i) = yn(na-i) -
creep_gains'*z(na-i) (the creep states after that sample). rate_hz is the sample rate."""

GRU_DOC = """GRU model (workbench), torch.nn.GRU's equations with gates in the order r, z, n.
Features of the input x (command for a forward model, displacement for an inverse one):
f(k) = [(x(k) - x_mean)/x_std; d(k); |d(k)|] with d(k) = (x(k) - x(k-1))/dx_std and d(0) = 0.
From h = 0: gi = W_ih*f + b_ih, gh = W_hh*h + b_hh (3H rows each: r, z, n);
r = sigmoid(gi_r + gh_r), z = sigmoid(gi_z + gh_z), n = tanh(gi_n + r.*gh_n);
h = (1 - z).*n + z.*h; y(k) = (fc_weight*h + fc_bias)*y_std + y_mean. rate_hz is the
sample rate."""


def narmax_fields(model) -> dict:
    H, D, na, A, skip, eq, static, oscale, ca = model.kernel_args()
    th, c, s = model.theta, model.config, model.scales
    return {"family": "narmax", "doc": NARMAX_DOC, "rate_hz": float(model.rate_hz),
            "na": c.na, "nb": c.nb, "nk": c.nk, "form": c.form, "hidden": H, "width": D,
            "W1": th[:H * D].reshape(H, D), "b1": th[H * D:H * D + H],
            "W2": th[H * D + H:H * D + 2 * H], "b2": float(th[H * D + 2 * H]),
            "creep_gains": model.creep_gains.copy(), "creep_poles": np.asarray(ca),
            "creep_taus_s": np.asarray(c.creep_taus_s, dtype=np.float64), "A": A,
            "skip": float(skip), "oscale": float(oscale), "eq": int(bool(eq)),
            "static_columns": np.asarray(static, dtype=np.int64), **s.as_dict()}


def gru_fields(model) -> dict:
    w, s = model.weights, model.scales
    return {"family": "gru", "doc": GRU_DOC, "rate_hz": float(model.rate_hz),
            "hidden": model.config.hidden, "inverse": int(model.config.inverse),
            "input": model.config.roles[0], "output": model.config.roles[1],
            "W_ih": w["gru.weight_ih_l0"], "W_hh": w["gru.weight_hh_l0"],
            "b_ih": w["gru.bias_ih_l0"], "b_hh": w["gru.bias_hh_l0"],
            "fc_weight": w["fc.weight"][0], "fc_bias": float(w["fc.bias"][0]),
            "x_mean": s.x_mean, "x_std": s.x_std, "dx_std": s.dx_std, "y_mean": s.y_mean,
            "y_std": s.y_std}


def _scalar(v) -> float:
    return float(np.asarray(v).reshape(-1)[0])


def _vec(v) -> np.ndarray:
    return np.asarray(v, dtype=np.float64).reshape(-1)


def _exogenous(f: dict, un: np.ndarray, k: int) -> np.ndarray:
    """The documented exogenous columns at k from the normalised commands ``un``."""
    nb, nk, form = int(_scalar(f["nb"])), int(_scalar(f["nk"])), str(f["form"]).strip()
    at = (lambda i: un[max(i, 0)])
    if form == "paper":
        return np.array([at(k - nk - j) for j in range(nb + 1)])
    ratio = _scalar(f["u_std"]) / _scalar(f["du_std"])
    d = [(at(k - nk - j) - at(k - nk - j - 1)) * ratio for j in range(nb)]
    return np.array([at(k - nk), *d, *([abs(v) for v in d] if form == "hysteretic" else [])])


def narmax_from_fields(f: dict, u: np.ndarray, y_first: np.ndarray) -> np.ndarray:
    """NARMAX_DOC, implemented from the file's variables alone. Shape: u (n,) -> y (n,)."""
    na = int(_scalar(f["na"]))
    W1, b1, W2, b2 = np.atleast_2d(f["W1"]), _vec(f["b1"]), _vec(f["W2"]), _scalar(f["b2"])
    c, a, A = _vec(f["creep_gains"]), _vec(f["creep_poles"]), np.atleast_2d(f["A"])
    static = _vec(f["static_columns"]).astype(int)
    y_mean, y_std = _scalar(f["y_mean"]), _scalar(f["y_std"])
    un = (u - _scalar(f["u_mean"])) / _scalar(f["u_std"])
    yn = (y_first[:na] - y_mean) / y_std
    z = np.full(c.size, yn[0] / (1 + c.sum()))
    Z = []
    for v in yn:
        ync = (v - np.sum(c * a * z)) / (1 + np.sum(c * (1 - a)))
        z = a * z + (1 - a) * ync
        Z.append(z)
    hist = np.array([yn[na - 1 - i] - c @ Z[na - 1 - i] for i in range(na)])

    def net(v):
        return W2 @ np.tanh(W1 @ v + b1) + b2

    out = list(y_first[:na])
    for k in range(na, u.size):
        x = np.concatenate([A @ hist, _exogenous(f, un, k)])
        o = net(x)
        if int(_scalar(f["eq"])):
            xr = np.zeros_like(x)
            xr[static] = x[static]
            o -= net(xr)
        ync = _scalar(f["oscale"]) * o + _scalar(f["skip"]) * hist[0]
        z = a * z + (1 - a) * ync
        out.append((ync + c @ z) * y_std + y_mean)
        hist = np.concatenate([[ync], hist[:-1]])
    return np.array(out)


def gru_from_fields(f: dict, x: np.ndarray) -> np.ndarray:
    """GRU_DOC, implemented from the file's variables alone. Shape: x (n,) -> y (n,)."""
    Wi, Wh = np.atleast_2d(f["W_ih"]), np.atleast_2d(f["W_hh"])
    bi, bh, fw = _vec(f["b_ih"]), _vec(f["b_hh"]), _vec(f["fc_weight"])
    H = int(_scalar(f["hidden"]))
    d = np.diff(x, prepend=x[0]) / _scalar(f["dx_std"])
    feats = np.stack([(x - _scalar(f["x_mean"])) / _scalar(f["x_std"]), d, np.abs(d)], 1)
    h, out = np.zeros(H), np.empty(x.size)
    for k in range(x.size):
        gi, gh = Wi @ feats[k] + bi, Wh @ h + bh
        r = 1 / (1 + np.exp(-(gi[:H] + gh[:H])))
        zg = 1 / (1 + np.exp(-(gi[H:2 * H] + gh[H:2 * H])))
        n = np.tanh(gi[2 * H:] + r * gh[2 * H:])
        h = (1 - zg) * n + zg * h
        out[k] = (fw @ h + _scalar(f["fc_bias"])) * _scalar(f["y_std"]) + _scalar(f["y_mean"])
    return out


def _write(path, fields: dict, target: str) -> None:
    if target == "npz":
        with open(path, "wb") as fh:  # np.savez would append .npz to a bare path
            np.savez(fh, **{k: np.asarray(v) for k, v in fields.items()})
    else:
        from scipy.io import savemat

        savemat(path, fields, oned_as="column")


def _read(path, target: str) -> dict:
    if target == "npz":
        with np.load(path, allow_pickle=False) as data:
            return {k: data[k] if data[k].dtype.kind != "U" else str(data[k]) for k in data}
    from scipy.io import loadmat

    raw = loadmat(path)
    return {k: (str(v[0]) if v.dtype.kind == "U" else v) for k, v in raw.items()
            if not k.startswith("__")}


def export_weights(model, cfg) -> dict:
    from workbench.export.onnx_export import _agreement, _record
    from workbench.export.verify import VerificationFailed
    from workbench.provenance import sha256_file, stamp

    family = getattr(model, "family", "?")
    if family not in ("narmax", "gru"):
        raise ConfigError(f"{cfg.model} is a {family} model; --target {cfg.target} exports "
                          "narmax and gru models")
    started = time.perf_counter()
    fields = narmax_fields(model) if family == "narmax" else gru_fields(model)
    x, y_first, source = _record(model, cfg)
    python = model.simulate(x, y_init=y_first) if family == "narmax" else model.simulate(x)
    with staged(cfg.out, force=cfg.force) as tmp:
        path = tmp / cfg.out.name
        _write(path, fields, cfg.target)
        back = _read(path, cfg.target)
        got = narmax_from_fields(back, x, y_first) if family == "narmax" else \
            gru_from_fields(back, x)
        result = {**_agreement(python, got, np.inf), "source": source}
        result["bound"], result["bound_on"] = BOUND, "max_rel_diff"
        result["passed"] = bool(result["max_rel_diff"] <= BOUND)
        if not result["passed"]:
            raise VerificationFailed(f"the recursion documented in {cfg.out.name}, run from its "
                                     f"fields, differs from the model by "
                                     f"{result['max_rel_diff']:.3g} relative; nothing was "
                                     "written")
        digest = sha256_file(path)
    return {"format": "workbench-export/1", "target": cfg.target, "top": family,
            "title": f"{family} model {cfg.model.name}: weights, scalings and lags",
            "precision": "double", "out": str(cfg.out), "sha256": digest,
            "fields": sorted(fields), "verified": result,
            "seconds": time.perf_counter() - started, **stamp()}
