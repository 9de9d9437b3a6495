"""The C generator: one set of templates, filled from a model's dimensions and weights and a
controller's settings.

Every deployable unit has a header and a source in ``templates/``: the model (`wb_narmax`:
the one-step recursion, its state and the predictor with exact derivatives), the linear
algebra (`wb_linalg`), and the controllers (`wb_nmpc`, `wb_dlmpc`, `wb_pid`), each function a
transcription of the Python function it names, operation for operation. What varies between
exports is filled in here: sizes as ``#define``s, so every array is fixed; weights and
scalings as ``static const`` tables printed with 17 significant digits (a double round-trips
exactly); the controller's settings and the plant's command limits. Constants the Python
runtime derives (``W1[:, :na] @ A``, the creep bank's denominators) are computed here by the
same Python expressions and printed, not recomputed in C, so both sides start from the same
bits.
"""

from __future__ import annotations

import hashlib
import math
import string
from dataclasses import asdict, dataclass, field
from importlib import resources

import numpy as np

from workbench.control.dlmpc import DlmpcController
from workbench.control.nmpc import MODES, NmpcController
from workbench.control.nmpc_filter import state_vector
from workbench.control.pid import PidController
from workbench.errors import ConfigError
from workbench.models.narmax_runtime import NarmaxState

PRECISIONS = ("double", "float")
UNITS = {"nmpc": ("wb_narmax", "wb_linalg", "wb_nmpc"),
         "dlmpc": ("wb_narmax", "wb_linalg", "wb_dlmpc"), "pid": ("wb_pid",),
         "narmax": ("wb_narmax",)}


@dataclass
class Generated:
    """An export's sources: ``files`` maps a path inside the folder to its text; ``top`` is
    the unit a caller steps (a controller, or the model's free run)."""

    top: str
    precision: str
    preview: int
    n_internals: int
    files: dict[str, str] = field(default_factory=dict)
    settings: dict = field(default_factory=dict)

    @property
    def sources(self) -> list[str]:
        return [f"{unit}.c" for unit in UNITS[self.top]]

    def digest(self) -> str:
        h = hashlib.sha256()
        for name in sorted(self.files):
            h.update(name.encode() + b"\0" + self.files[name].encode() + b"\0")
        return h.hexdigest()


def template(name: str) -> string.Template:
    return string.Template(resources.files("workbench.export").joinpath("templates", name)
                           .read_text())


def num(x: float) -> str:
    """A double as a C literal that reads back to the same bits (inf for an unlimited slew)."""
    x = float(x)
    if math.isinf(x):
        return "WB_INF" if x > 0 else "(-WB_INF)"
    if math.isnan(x):
        raise ConfigError("a NaN in the model or controller cannot be exported; retrain it")
    text = repr(x)
    return text if any(c in text for c in ".en") else text + ".0"


def table(name: str, values, dims: str, storage: str = "static const") -> str:
    """``static const wb_real NAME[dims] = {…};`` with rows wrapped at 100 columns."""
    arr = np.asarray(values, dtype=np.float64)
    if arr.ndim == 1:
        body = _wrap([f"WB_K({num(v)})" for v in arr] or ["WB_K(0.0)"], "    ")
        return f"{storage} wb_real {name}{dims} = {{\n{body}\n}};"
    rows = [("    {\n" + _wrap([f"WB_K({num(v)})" for v in row] or ["WB_K(0.0)"], "        ")
             + "\n    }") for row in arr]
    if not rows:
        rows = ["    {WB_K(0.0)}"]
    return f"{storage} wb_real {name}{dims} = {{\n" + ",\n".join(rows) + "\n};"


def _wrap(items: list[str], indent: str) -> str:
    lines, line = [], indent
    for item in items:
        piece = item + ", "
        if len(line) + len(piece) > 100 and line.strip():
            lines.append(line.rstrip())
            line = indent
        line += piece
    lines.append(line.rstrip().rstrip(","))
    return "\n".join(lines)


def real_header(precision: str) -> str:
    if precision not in PRECISIONS:
        raise ConfigError(f"precision is double or float, got {precision!r}")
    return template("wb_real.h").substitute(precision=precision,
                                            is_float=int(precision == "float"))


def model_files(st: NarmaxState, *, horizon: int, decisions: int, name: str,
                source: str) -> dict[str, str]:
    """wb_narmax.{h,c} for the model behind ``st``, predicting up to ``horizon`` samples and
    differentiating for up to ``decisions`` variables."""
    m = st.model
    s = st.s
    na, nc = st.na, st.ca.size
    if st.eq and list(m.lags.static_columns()) != [0, na]:
        raise ConfigError("this NARMAX model's rest columns are not [0, na]; it has no C form")
    creep = st.creep
    dims = dict(H=st.H, D=st.D, na=na, nb=st.nb, nk=st.nk, nc=nc, P=st.upast.size,
                form=st.form, eq=int(bool(st.eq)), ntheta=st.theta.size, horizon=horizon,
                decisions=decisions, rate_hz=num(m.rate_hz), model_name=name,
                model_source=source)
    creep_den, creep_total = 1.0, 1.0  # narmax_kernels.creep_states sums in this order
    for q in range(nc):
        creep_den += float(creep[q]) * (1.0 - float(st.ca[q]))
        creep_total += float(creep[q])
    total = 1.0 + float(np.sum(creep))  # NarmaxState.reset
    consts = "\n".join([
        "/* θ = [W1 (H·D, row-major), b1 (H), W2 (H), b2, c (NC)] */",
        table("THETA", st.theta, "[WB_NTHETA]"),
        "/* W1[:, :na] · A: the hidden layer's weights on the creep-free output lags */",
        table("WH", st.Wh if na else np.zeros((st.H, 1)), "[WB_H][WB_NA_N]"),
        "/* A: the output lags' regressor coordinates (increments by dy_std) */",
        table("A", st.A if na else np.zeros((1, 1)), "[WB_NA_N][WB_NA_N]"),
        table("wb_narmax_poles", st.ca, "[WB_NC_N]", "const"),
        table("wb_narmax_creep", creep, "[WB_NC_N]", "const"),
        f"static const wb_real SKIP = WB_K({num(st.skip)});  /* y_nc(k−1)'s weight */",
        f"static const wb_real OSCALE = WB_K({num(st.oscale)});  /* the net's output scale */",
        f"static const wb_real DEN = WB_K({num(st.den)});  /* 1 + Σ c(1 − a) */",
        f"static const wb_real TOTAL = WB_K({num(total)});  /* 1 + Σ c */",
        f"static const wb_real CREEP_DEN = WB_K({num(creep_den)});  /* the same, summed in "
        "creep_states' order */",
        f"static const wb_real CREEP_TOTAL = WB_K({num(creep_total)});",
        f"static const wb_real U_RATIO = WB_K({num(s.u_std / s.du_std)});  /* u_std/du_std */",
    ])
    scales = {k: num(getattr(s, k)) for k in ("u_mean", "u_std", "y_mean", "y_std", "du_std",
                                              "dy_std")}
    return {"wb_narmax.h": template("wb_narmax.h").substitute(dims),
            "wb_narmax.c": template("wb_narmax.c").substitute(dims, constants=consts,
                                                              **scales)}


def _limits(limits, rate_hz: float) -> dict:
    return {"lo": num(limits.lo), "hi": num(limits.hi), "slew_c": num(limits.slew_per_step),
            "slew": "unlimited" if math.isinf(limits.slew_per_step)
            else f"{limits.slew_per_step:.6g}", "rate_hz": f"{rate_hz:g}"}


def _nmpc(ctl: NmpcController, name: str, source: str) -> tuple[dict, dict, int, int]:
    c, st = ctl.config, ctl.state
    dist = state_vector(MODES[c.state], 0.0, pole=c.disturbance_pole,
                        noise=(c.noise_um or 0.0) / st.s.y_std, window=c.innovation_window)
    values = dict(n1=c.n1, n2=c.n2, nu=c.nu, max_iter=c.max_iter, mode=int(dist[0]),
                  rho=num(c.rho), eps=num(c.eps), lam0=num(c.lam0), lam_max=num(1e12),
                  pole=num(dist[1]), sigma2=num(dist[4]), S0=num(dist[5]),
                  inv_window=num(dist[6]), gain_min=num(dist[7]), gain_max=num(dist[8]),
                  handover_start=num(dist[10]), handover_end=num(dist[11]), source=source,
                  internals=", ".join(ch.name[4:] for ch in ctl.channels),
                  **_limits(ctl.limits, st.model.rate_hz))
    files = model_files(st, horizon=c.n2, decisions=c.nu, name=name, source=source)
    settings = {"config": asdict(c), "state": c.state}
    return files | _unit("wb_nmpc", values), settings, c.n2, len(ctl.channels)


def _dlmpc(ctl: DlmpcController, name: str, source: str) -> tuple[dict, dict, int, int]:
    c, st = ctl.config, ctl.state
    values = dict(ny=c.ny, rho=num(c.rho), rho_n=num(c.rho / st.s.u_std ** 2), source=source,
                  **_limits(ctl.limits, st.model.rate_hz))
    files = model_files(st, horizon=1, decisions=1, name=name, source=source)
    return files | _unit("wb_dlmpc", values), {"config": asdict(c)}, c.ny, \
        len(ctl.channels)


def _pid(ctl: PidController, name: str, source: str) -> tuple[dict, dict, int, int]:
    c = ctl.config
    values = dict(kp=num(c.kp), ki=num(c.ki), kd=num(c.kd), n=f"{c.n:g}",
                  tracking_periods=f"{c.tracking_periods:g}", lookahead=int(c.lookahead),
                  ts=num(ctl.ts), a=num(ctl.a), kt=num(ctl.kt), source=source,
                  **_limits(ctl.limits, 1.0 / ctl.ts))
    return _unit("wb_pid", values), {"config": asdict(c)}, 1, len(ctl.channels)


def _unit(unit: str, values: dict) -> dict[str, str]:
    return {f"{unit}.h": template(f"{unit}.h").substitute(values),
            f"{unit}.c": template(f"{unit}.c").substitute(values)}


CONTROLLERS = {NmpcController: ("nmpc", _nmpc), DlmpcController: ("dlmpc", _dlmpc),
               PidController: ("pid", _pid)}


def controller_sources(ctl, *, precision: str = "double", name: str = "model",
                       source: str = "a workbench model") -> Generated:
    """The C of an already-built controller: its model's unit, the linear algebra it needs,
    its own unit."""
    entry = CONTROLLERS.get(type(ctl))
    if entry is None:
        raise ConfigError(f"the {getattr(ctl, 'name', type(ctl).__name__)} controller has no C "
                          f"form; C export covers {', '.join(k for k, _ in CONTROLLERS.values())}")
    top, build = entry
    files, settings, preview, n_internals = build(ctl, name, source)
    if "wb_linalg.h" not in files and top != "pid":
        files |= {"wb_linalg.h": template("wb_linalg.h").substitute(),
                  "wb_linalg.c": template("wb_linalg.c").substitute()}
    gen = Generated(top, precision, preview, n_internals, settings=settings)
    gen.files = {"wb_real.h": real_header(precision), **files, **host_files(top)}
    return gen


def model_sources(model, *, precision: str = "double", name: str = "model",
                  source: str = "a workbench model") -> Generated:
    """The C of a NARMAX model alone: its one-step recursion, state and predictor."""
    st = NarmaxState(model)
    gen = Generated("narmax", precision, 0, 0)
    gen.files = {"wb_real.h": real_header(precision),
                 **model_files(st, horizon=1, decisions=1, name=name, source=source),
                 **host_files("narmax")}
    return gen


_REPLAY = {
    "declaration": """/* n steps, open loop:
 * command_v[k] = wb_${top}_step(c, reference_um + k, measurement_um[k]),
 * so reference_um holds n − 1 + WB_${TOP}_PREVIEW values and measurement_um[k] = y(k−1).
 * internals (n × WB_${TOP}_N_INTERNALS) and step_ns (each step's time) may be NULL. */
void wb_host_replay(wb_${top} *c, long n, const wb_real *reference_um,
                    const wb_real *measurement_um, wb_real *command_v, wb_real *internals,
                    double *step_ns);""",
    "body": """void wb_host_replay(wb_${top} *c, long n, const wb_real *reference_um,
                    const wb_real *measurement_um, wb_real *command_v, wb_real *internals,
                    double *step_ns)
{
    long k;
    double t0, t1;
    for (k = 0; k < n; ++k) {
        t0 = now_ns();
        command_v[k] = wb_${top}_step(c, reference_um + k, measurement_um[k]);
        t1 = now_ns();
        if (step_ns != NULL)
            step_ns[k] = t1 - t0;
        if (internals != NULL)
            wb_${top}_internals(c, internals + k * WB_${TOP}_N_INTERNALS);
    }
}""",
}
_FREE_RUN = {
    "declaration": """/* NarmaxModel.simulate in C: y_um[k] for WB_NA ≤ k < n from the commands
 * u_v[0 … n−1] and the first WB_NA measured samples y_um[0 … WB_NA−1], which stay.
 * step_ns may be NULL. */
void wb_host_free_run(long n, const wb_real *u_v, wb_real *y_um, double *step_ns);""",
    "body": """void wb_host_free_run(long n, const wb_real *u_v, wb_real *y_um, double *step_ns)
{
    wb_narmax_run r;
    long k;
    double t0, t1;
    wb_narmax_start(&r, y_um, u_v);
    for (k = WB_NA; k < n; ++k) {
        t0 = now_ns();
        y_um[k] = wb_narmax_free_step(&r, u_v[k]);
        t1 = now_ns();
        if (step_ns != NULL)
            step_ns[k] = t1 - t0;
    }
}""",
}


def host_files(top: str) -> dict[str, str]:
    """host/wb_host.{h,c}: replay and timing on a PC (the binding's and benchmark's entry)."""
    parts = _FREE_RUN if top == "narmax" else _REPLAY
    values = {"top": top, "TOP": top.upper()}
    decl = string.Template(parts["declaration"]).substitute(values)
    body = string.Template(parts["body"]).substitute(values)
    return {"host/wb_host.h": template("host/wb_host.h").substitute(top=top,
                                                                    declarations=decl),
            "host/wb_host.c": template("host/wb_host.c").substitute(top=top, body=body)}
