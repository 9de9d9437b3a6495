"""Verification of an export: the C and the Python runtime run the same recorded steps and
must agree.

A controller is replayed open loop on a trial's record — at step k both get the logged
reference preview r(k …) and the logged measurement y(k−1), and keep their own state (the
commands they decided, the plan, λ, the filter) — so that a difference is the arithmetic's
alone and no closed loop amplifies it. The record is a logged trial (``--log``) or, by default,
a trial the Python controller runs now on the plant's simulator. A model is run free on a
record's commands from its first measured samples, as `NarmaxModel.simulate` does.

Agreement is normwise: ``max_rel_diff`` = max_k |u_C(k) − u_Py(k)| / max_k |u_Py(k)| (a
command near 0 V would make a per-sample ratio meaningless). Bounds: 1e-9 in double for every
unit; DL-MPC 1e-7, because its finite-difference linearisation at the |Δu| kink amplifies
rounding (the Python DL-MPC differs from itself by 5e-9 over the same 10,000 steps when OpenBLAS
runs its generic kernel instead of the Haswell one: `docs/export.md`).

A float controller is verified in closed loop instead: an open-loop replay has no feedback,
so the float and the double controller, fed the same recorded measurements, part ways on
their own command histories (4 % and more over 10,000 steps on `p753`), which says nothing of
how the float one controls. In closed loop on the same simulator, seed and reference both
track, and their commands agree to 2e-3 (`docs/export.md`); the bound is 1e-2, and the
tracking RMS of both is reported.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from workbench.errors import ConfigError, WorkbenchError

STEPS = 10_000
BOUNDS = {"double": {"nmpc": 1e-9, "pid": 1e-9, "dlmpc": 1e-7, "narmax": 1e-9},
          "float": {"nmpc": 1e-2, "pid": 1e-2, "dlmpc": 1e-2, "narmax": 1e-4}}


class VerificationFailed(WorkbenchError, RuntimeError):
    """The C and the Python runtime disagree beyond the bound."""


@dataclass
class Record:
    """Inputs of an open-loop replay. Step k reads ``reference[k : k + preview]`` and
    ``measurement[k]`` = y(k−1); ``rest`` = (displacement, command) of the rest sample.
    ``command`` holds the logged commands (the model's free run is driven by them)."""

    reference: np.ndarray
    measurement: np.ndarray
    command: np.ndarray
    rest: tuple[float, float]
    source: dict = field(default_factory=dict)

    @property
    def steps(self) -> int:
        return self.measurement.size


def from_columns(columns: dict, steps: int, preview: int, source: dict) -> Record:
    """A record from a trial's columns (the rest sample first, then one row per step)."""
    ref = np.asarray(columns["reference"], dtype=np.float64)
    y = np.asarray(columns["displacement"], dtype=np.float64)
    u = np.asarray(columns["command"], dtype=np.float64)
    finite = np.isfinite(ref[1:])
    available = int(np.argmin(finite)) if not finite.all() else ref.size - 1
    if available < steps:
        raise ConfigError(f"{source.get('path', 'the trial')} has {available} control steps to "
                          f"replay; verification needs {steps} (a longer trial, or --steps "
                          f"{available})")
    preview_ref = ref[1:available + 1][:steps + preview - 1]
    if preview_ref.size < steps + preview - 1:
        preview_ref = np.concatenate([preview_ref, np.full(steps + preview - 1 -
                                                           preview_ref.size, preview_ref[-1])])
    return Record(np.ascontiguousarray(preview_ref), np.ascontiguousarray(y[:steps]),
                  np.ascontiguousarray(u[:steps + 1]), (float(y[0]), float(u[0])),
                  {**source, "steps": steps})


def from_log(path, steps: int, preview: int, rate_hz: float) -> Record:
    """A record from a session log: a trial (controllers) or any log with command and
    displacement (a model's free run)."""
    from workbench.logs import read_log
    from workbench.provenance import sha256_file

    log = read_log(path)
    frame = log.frame()
    rate = float(log.session.get("rate_hz", rate_hz))
    if not math.isclose(rate, rate_hz, rel_tol=1e-9):
        raise ConfigError(f"{path} was logged at {rate:g} Hz; the export runs at {rate_hz:g} Hz")
    need = {"command", "displacement"} | ({"reference"} if preview else set())
    missing = sorted(need - set(frame.columns))
    if missing:
        raise ConfigError(f"{path} has no {', '.join(missing)} column; verification replays a "
                          "trial log (`workbench trial … --out FILE.mcap`)")
    columns = {k: frame[k].to_numpy() for k in need}
    if not preview:
        columns["reference"] = columns["displacement"]
    return from_columns(columns, steps, max(preview, 1),
                        {"kind": "log", "path": str(path), "sha256": sha256_file(path)})


def trial_record(ctl, plant, reference: np.ndarray, *, seed: int, steps: int,
                 source: dict) -> Record:
    """A trial of the Python controller on ``plant`` (its own closed loop), as the record."""
    from workbench.loop import closed_loop

    result = closed_loop(plant, ctl, reference[:steps + ctl.preview], seed=seed)
    if result.status != "completed":
        raise VerificationFailed(f"the verification trial of the Python controller ended "
                                 f"{result.status}: {result.reason}; give a logged trial "
                                 "with --log")
    return from_columns(result.columns, steps, ctl.preview, {**source, "kind": "trial",
                                                             "seed": seed})


def python_commands(ctl, rec: Record) -> np.ndarray:
    """The Python controller replayed open loop on ``rec``."""
    ctl.reset(measurement=rec.rest[0], command=rec.rest[1])
    p, ref, y = ctl.preview, rec.reference, rec.measurement
    out = np.empty(rec.steps)
    for k in range(rec.steps):
        out[k] = ctl.step(reference=ref[k:k + p], measurement=float(y[k]))
    return out


def c_commands(binding, rec: Record) -> tuple[np.ndarray, np.ndarray]:
    """The C controller replayed open loop on ``rec``, in one call; its step times [ns]."""
    ffi, lib, dt = binding.ffi, binding.lib, binding.dtype
    c = ffi.new(f"wb_{binding.top} *")
    getattr(lib, f"wb_{binding.top}_reset")(c, rec.rest[0], rec.rest[1])
    ref = np.ascontiguousarray(rec.reference, dtype=dt)
    y = np.ascontiguousarray(rec.measurement, dtype=dt)
    u = np.zeros(rec.steps, dtype=dt)
    ns = np.zeros(rec.steps)
    lib.wb_host_replay(c, rec.steps, _ptr(ffi, ref), _ptr(ffi, y), _ptr(ffi, u), ffi.NULL,
                       _ptr(ffi, ns, "double *"))
    return u.astype(np.float64), ns


def c_free_run(binding, u: np.ndarray, y_first: np.ndarray) -> np.ndarray:
    """The model's free run in C over the commands ``u``, from ``y_first`` (its first na)."""
    ffi, dt = binding.ffi, binding.dtype
    uu = np.ascontiguousarray(u, dtype=dt)
    y = np.zeros(u.size, dtype=dt)
    y[:y_first.size] = y_first
    binding.lib.wb_host_free_run(u.size, _ptr(ffi, uu), _ptr(ffi, y), ffi.NULL)
    return y.astype(np.float64)


def _ptr(ffi, arr: np.ndarray, kind: str = "wb_real *"):
    return ffi.cast(kind, ffi.from_buffer(arr))


def agreement(python: np.ndarray, c: np.ndarray, bound: float) -> dict:
    """How closely ``c`` follows ``python`` (normwise, module docstring)."""
    diff = np.abs(c - python)
    scale = float(np.max(np.abs(python))) or 1.0
    worst = int(np.argmax(diff)) if diff.size else 0
    rel = float(diff.max() / scale) if diff.size else 0.0
    if not np.all(np.isfinite(c)):
        rel = math.inf
    return {"steps": int(python.size), "max_abs_diff": float(diff.max()) if diff.size else 0.0,
            "max_rel_diff": rel, "identical_steps": int(np.sum(c == python)),
            "worst_step": worst, "bound": bound, "bound_on": "max_rel_diff",
            "passed": bool(rel <= bound)}


def verify_controller(ctl, binding, rec: Record, precision: str, top: str) -> dict:
    python = python_commands(ctl, rec)
    c, ns = c_commands(binding, rec)
    result = agreement(python, c, BOUNDS[precision][top])
    result["c_step_ns"] = {"p50": float(np.percentile(ns, 50)),
                           "p99": float(np.percentile(ns, 99)), "max": float(ns.max())}
    return {"source": rec.source, **result}


def verify_model(model, binding, u: np.ndarray, y: np.ndarray, precision: str,
                 source: dict) -> dict:
    """The free run of NarmaxModel.simulate and of the C over the same commands."""
    na = model.config.na
    python = model.simulate(u, y_init=y[:max(na, 1)])
    c = c_free_run(binding, u, y[:na])
    return {"source": source, **agreement(python[na:], c[na:], BOUNDS[precision]["narmax"])}


def verify_closed_loop(ctl, binding, gen, plant, reference: np.ndarray, *, settle_n: int,
                       seed: int, steps: int, precision: str) -> dict:
    """The Python controller and its C twin each in a closed-loop trial on ``plant`` (the
    same seed and reference): their commands and their tracking RMS."""
    from workbench.export.backend import CController
    from workbench.loop import closed_loop

    runs = {}
    for name, c in (("python", ctl), ("c", CController(ctl, binding, gen))):
        result = closed_loop(plant, c, reference[:steps], seed=seed)
        if result.status != "completed":
            raise VerificationFailed(f"the {name} controller's verification trial ended "
                                     f"{result.status}: {result.reason}")
        runs[name] = result.columns
    out = agreement(runs["python"]["command"], runs["c"]["command"], BOUNDS[precision][gen.top])
    rms = {name: float(np.sqrt(np.mean((cols["reference"][1 + settle_n:] -
                                        cols["displacement"][1 + settle_n:]) ** 2)))
           for name, cols in runs.items()}
    return {"source": {"kind": "closed-loop trials", "plant": plant.info.name, "seed": seed,
                       "steps": steps}, **out, "rms_um": rms,
            "rms_ratio": rms["c"] / rms["python"] if rms["python"] else math.nan}


def check(result: dict, what: str) -> None:
    if not result["passed"]:
        raise VerificationFailed(
            f"the exported {what} disagrees with the Python runtime: max relative difference "
            f"{result['max_rel_diff']:.3g} over {result['steps']} steps (bound "
            f"{result['bound']:g}, worst at step {result['worst_step']}); nothing was written")
