"""The ``workbench export`` stage: a model or a controller out to C, ONNX, .npz or .mat.

`run_export` routes on the target and on what is exported; every refusal names the option
and what to do instead. Model weights are read through the model objects
(`workbench.models.artifacts.load`), never from the artifact's files.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from workbench.errors import ConfigError

TARGETS = ("c", "onnx", "npz", "mat")
C_CONTROLLERS = ("nmpc", "dlmpc", "pid")
VERIFY_SEED = 1


@dataclass(frozen=True)
class ExportConfig:
    target: str
    out: Path
    model: Path | None = None
    controller: str | None = None
    precision: str = "double"
    compile: bool = True
    log: Path | None = None
    steps: int = 10_000
    force: bool = False
    plant: str = "p753"
    plant_args: dict[str, Any] = field(default_factory=dict)
    rate_hz: float | None = None
    options: dict[str, Any] = field(default_factory=dict)


def run_export(cfg: ExportConfig) -> dict:
    """Export as ``cfg`` says; returns the manifest (what was written, how it was verified)."""
    if cfg.target not in TARGETS:
        raise ConfigError(f"unknown --target {cfg.target!r}; choose one of {', '.join(TARGETS)}")
    if cfg.steps < 1:
        raise ConfigError(f"--steps is a number of control steps ≥ 1, got {cfg.steps}")
    if cfg.controller is not None:
        if cfg.target != "c":
            raise ConfigError(f"--controller exports to --target c only; a model's weights go "
                              f"to {cfg.target} with `workbench export models/NAME --target "
                              f"{cfg.target}`")
        return export_controller(cfg)
    if cfg.model is None:
        raise ConfigError("give a model folder (`workbench export models/NAME --target …`) or "
                          "--controller NAME (with --model for nmpc and dlmpc)")
    if cfg.options:
        raise ConfigError(f"--set applies to a --controller export (got {', '.join(cfg.options)})")
    from workbench.models.artifacts import load

    from workbench.export.folder import check_output

    check_output(cfg.out, force=cfg.force)
    model = load(cfg.model)
    if cfg.target == "c":
        return export_model_c(model, cfg)
    if cfg.precision != "double" and cfg.target != "onnx":
        raise ConfigError(f"--float applies to --target c and onnx; {cfg.target} files keep "
                          "the weights in double")
    if cfg.target == "onnx":
        from workbench.export.onnx_export import export_onnx

        return export_onnx(model, cfg)
    from workbench.export.weights import export_weights

    return export_weights(model, cfg)


def _name(path: Path | None) -> str:
    return Path(path).name if path is not None else "none"


def export_model_c(model, cfg: ExportConfig) -> dict:
    from workbench.export import verify as V
    from workbench.export.c_export import base_manifest, model_provenance, write_c
    from workbench.export.cgen import model_sources

    family = getattr(model, "family", "?")
    if family != "narmax":
        other = "--target onnx, npz or mat" if family == "gru" else "no other target yet"
        raise ConfigError(f"{cfg.model} is a {family} model, which has no C form; --target c "
                          f"exports NARMAX models and the nmpc, dlmpc and pid controllers "
                          f"({family}: {other})")
    dataset = model.artifact.get("dataset", {}).get("id")
    gen = model_sources(model, precision=cfg.precision, name=_name(cfg.model),
                        source=f"{cfg.model} (dataset {dataset})")
    u, y, source = _model_record(model, cfg)
    c = model.config
    manifest = base_manifest(
        gen, title=f"NARMAX model {_name(cfg.model)} ({c.hidden} neurons, {c.form}), C99",
        what=(f"The NARMAX model `{cfg.model}` identified on `{dataset}` at "
              f"{model.rate_hz:g} Hz: na = {c.na}, nb = {c.nb}, nk = {c.nk}, {c.hidden} tanh "
              f"neurons, the {c.form} regressor, creep bank τ = {list(c.creep_taus_s)} s."),
        what_short="model", model=model_provenance(cfg.model, model),
        rate_hz=float(model.rate_hz), settings={"na": c.na, "nb": c.nb, "nk": c.nk,
                                                "hidden": c.hidden, "form": c.form,
                                                "creep_taus_s": list(c.creep_taus_s)})
    return write_c(gen, cfg.out, force=cfg.force, compile=cfg.compile, manifest=manifest,
                   verify=lambda b: V.verify_model(model, b, u, y, cfg.precision, source),
                   rec_values={"rate_hz": float(model.rate_hz)})


def _model_record(model, cfg: ExportConfig) -> tuple[np.ndarray, np.ndarray, dict]:
    """The commands a model's free run is verified on, and its first measured samples: a
    logged session, or a seeded 1–200 Hz multisine over u_mean ± u_std from y_mean."""
    from workbench.excitation import Range, make_excitation, prepare

    n = cfg.steps + model.config.na  # the first na samples start the run: steps predictions
    if cfg.log is not None:
        from workbench.export.verify import from_log

        rec = from_log(cfg.log, n, 0, float(model.rate_hz))
        return rec.command[:n], rec.measurement[:n], rec.source
    s, rate = model.scales, float(model.rate_hz)
    band = (1.0, min(200.0, rate / 10))
    e = prepare(make_excitation("multisine", band_hz=band),
                limits=Range(s.u_mean - s.u_std, s.u_mean + s.u_std), rate_hz=rate,
                duration_s=n / rate, seed=VERIFY_SEED, plant="the model's input range")
    u = e.render(rate_hz=rate, duration_s=n / rate, seed=VERIFY_SEED)
    y = np.full(u.size, s.y_mean)
    return u, y, {"kind": "excitation", "steps": cfg.steps, "seed": VERIFY_SEED,
                  "description": f"a {band[0]:g}–{band[1]:g} Hz multisine over u_mean ± u_std "
                                 f"(seed {VERIFY_SEED}), from y_mean"}


def export_controller(cfg: ExportConfig) -> dict:
    from workbench.models.artifacts import load
    from workbench.composition import make_plant

    from workbench.export.folder import check_output

    name = cfg.controller
    if name not in C_CONTROLLERS:
        raise ConfigError(f"the {name} controller has no C form; --controller exports "
                          f"{', '.join(C_CONTROLLERS)}")
    if name == "pid" and not {"kp", "ki"} & set(cfg.options):
        raise ConfigError("a PID is exported with its gains: --set kp=… ki=… [kd=…] (a trial "
                          "prints the tuned ones on its `tuned` line)")
    check_output(cfg.out, force=cfg.force)
    model = load(cfg.model) if cfg.model is not None else None
    rate = cfg.rate_hz or (float(model.rate_hz) if model is not None else None)
    plant = make_plant(cfg.plant, args=cfg.plant_args, rate_hz=rate)
    try:
        return _export_controller(cfg, name, model, plant)
    finally:
        plant.close()


def _export_controller(cfg: ExportConfig, name: str, model, plant) -> dict:
    from workbench.composition.controllers import BuildContext, build_controller
    from workbench.export import verify as V
    from workbench.export.c_export import base_manifest, model_provenance, write_c
    from workbench.export.cgen import controller_sources

    if cfg.log is None and cfg.compile and not plant.info.simulated:
        raise ConfigError(f"{cfg.plant} is a real stage: the export does not run a verification "
                          "trial on it; give a logged trial with --log FILE.mcap")
    if cfg.log is not None and cfg.precision == "float":
        raise ConfigError("a float controller is verified in closed loop on a simulator "
                          "(docs/export.md), not on --log; drop --log, or export in double")
    reference, settle_n, gain = verification_reference(plant, model, cfg.steps)
    ctl = build_controller(name, BuildContext(plant=plant, reference=reference,
                                              settle_n=settle_n, model=model,
                                              options=dict(cfg.options)))
    dataset = model.artifact.get("dataset", {}).get("id") if model is not None else None
    gen = controller_sources(ctl, precision=cfg.precision, name=_name(cfg.model),
                             source=f"{cfg.model} (dataset {dataset}) on {cfg.plant}"
                             if model is not None else f"the plant {cfg.plant}")
    rec = None
    if cfg.compile and cfg.precision == "double":
        rec = (V.from_log(cfg.log, cfg.steps, ctl.preview, plant.info.rate_hz) if cfg.log
               else V.trial_record(ctl, plant, reference, seed=VERIFY_SEED, steps=cfg.steps,
                                   source={"plant": cfg.plant}))

    def verify(binding):
        if rec is not None:
            return V.verify_controller(ctl, binding, rec, cfg.precision, gen.top)
        return V.verify_closed_loop(ctl, binding, gen, plant, reference, settle_n=settle_n,
                                    seed=VERIFY_SEED, steps=cfg.steps, precision=cfg.precision)
    info = plant.info
    track = rec.reference if rec is not None else reference[settle_n:]
    rest = rec.rest if rec is not None else (float(reference[0]), info.rest_v)
    rec_values = {"rate_hz": info.rate_hz, "rest_u": rest[1], "rest_y": rest[0],
                  "ref_lo": float(np.min(track)), "ref_hi": float(np.max(track)),
                  "gain": float(gain)}
    settings = {**gen.settings.get("config", {}), "command_range_v": [info.command_min_v,
                                                                      info.command_max_v],
                "slew_v_per_period": ctl.limits.slew_per_step
                if math.isfinite(ctl.limits.slew_per_step) else None}
    manifest = base_manifest(
        gen, title=f"{name.upper()} controller for {cfg.plant} at {info.rate_hz:g} Hz, C99",
        what=(f"The `{name}` controller as `workbench trial --controller {name}` builds it for "
              f"the plant `{cfg.plant}`" + (f", predicting with the NARMAX model `{cfg.model}` "
                                            f"(dataset `{dataset}`)" if model is not None
                                            else "") + "."),
        what_short=f"{name} controller", model=model_provenance(cfg.model, model),
        plant=info.record(cfg.plant, cfg.plant_args), controller=ctl.describe(),
        rate_hz=info.rate_hz, settings=settings)
    return write_c(gen, cfg.out, force=cfg.force, compile=cfg.compile, manifest=manifest,
                   verify=verify, rec_values=rec_values)


def verification_reference(plant, model, steps: int) -> tuple[np.ndarray, int, float]:
    """The default verification trial's reference: a 10 Hz sine (at most rate/20) filling
    the model's training range (without a model: a quarter of the command range times the
    stage's static gain), after the trial's 0.2 s settling ramp. Also the static gain. A real
    stage is not touched (zeros: its record comes from --log)."""
    from workbench.excitation import Range
    from workbench.references import ReferenceSpec, render
    from workbench.loop import settling
    from workbench.tuning.iae import static_gain

    info = plant.info
    rate = info.rate_hz
    settle_n = min(round(0.2 * rate), steps // 5)
    if not info.simulated:  # never move a real stage to export: the record is a --log
        return np.zeros(steps + 64), settle_n, 1.0
    start = plant.reset(VERIFY_SEED).displacement_um
    f = min(10.0, rate / 20)
    ranges = (getattr(model, "artifact", None) or {}).get("dataset", {}).get("ranges", {})
    gain = 1.0 if model is not None else static_gain(plant, VERIFY_SEED)
    if "displacement" in ranges:
        spec, reachable = ReferenceSpec.parse("sine", {"frequency_hz": f}), \
            Range(*ranges["displacement"])
    else:
        span = gain * (info.command_max_v - info.command_min_v) / 4
        spec = ReferenceSpec.parse("sine", {"frequency_hz": f, "offset": start + span / 2,
                                            "amplitude": abs(span) * 0.4})
        reachable = None
    n_track = steps - settle_n + 64  # the longest preview past the last step
    track = render(spec, rate_hz=rate, duration_s=n_track / rate, seed=VERIFY_SEED,
                   start=start, reachable=reachable)
    return np.concatenate([settling(start, float(track[0]), settle_n / rate, rate), track]), \
        settle_n, gain
