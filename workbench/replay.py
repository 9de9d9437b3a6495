"""Offline replay: a logged trial's reference (and, for simulators, its seed) through another
controller, against a simulator or against an identified model as digital twin.

The replay is a trial like any other — same loop, same log format, same metrics — whose
session also says which log it replays. Against ``model:models/NAME`` the twin starts from the
logged trial's rest sample and is limited to the logged plant's command range.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

import numpy as np

from workbench.errors import ConfigError, LogFormatError
from workbench.logs import read_log
from workbench.trials import TrialConfig, TrialSummary, run_trial
from workbench.twin import PREFIX, ModelPlant


def logged_reference(log) -> tuple[np.ndarray, np.ndarray, tuple[float, float]]:
    """(settling, tracking) references of a trial log and its rest (command, displacement)."""
    session = log.session
    if session.get("kind") != "trial":
        raise LogFormatError(f"{log.path} is a {session.get('kind', 'unknown')} log; replay "
                             "takes a trial log (`workbench trial … --out FILE.mcap`)")
    frame = log.frame()
    t = frame["t_ns"].to_numpy()
    ref = frame["reference"].to_numpy()
    phases = session["phases_ns"]
    settle = phases.get("settle") or []
    lo, hi = phases["tracking"]
    s_sel = (t >= settle[0]) & (t <= settle[1]) if settle else np.zeros(t.size, bool)
    t_sel = (t >= lo) & (t <= hi)
    if not t_sel.any():
        raise LogFormatError(f"{log.path}: no tracking samples to replay")
    track = ref[t_sel]
    if not np.all(np.isfinite(track)):
        track = track[:int(np.argmax(~np.isfinite(track)))]  # a trial that stopped early
    rest = (float(frame["command"][0]), float(frame["displacement"][0]))
    return ref[s_sel], track, rest


def run_replay(log_path: Path, *, controller: str, out: Path, plant: str | None = None,
               plant_args: dict | None = None, model=None, model_path: Path | None = None,
               options: dict | None = None, force: bool = False,
               resolve: Callable[[Path], Path] = lambda p: p,
               on_progress: Callable | None = None) -> TrialSummary:
    from workbench.control import make_controller
    from workbench.models.artifacts import load
    from workbench.plants import make_plant

    log = read_log(log_path)
    settle, track, rest = logged_reference(log)
    session = log.session
    rate = float(session["rate_hz"])
    spec = plant or session["plant"]["spec"]
    if spec.startswith(PREFIX):
        twin_model = load(resolve(Path(spec[len(PREFIX):])))
        lo, hi = session["plant"]["command_range_v"]

        def factory():
            return ModelPlant(twin_model, name=spec, rest=rest, command_range=(lo, hi))
    else:
        args = plant_args if plant_args is not None else (
            session["plant"].get("args", {}) if plant is None else {})

        def factory():
            return make_plant(spec, args=args, rate_hz=rate)
    probe = factory()
    if not math.isclose(probe.info.rate_hz, rate, rel_tol=1e-9):
        raise ConfigError(f"{spec} runs at {probe.info.rate_hz:g} Hz but {log_path} was logged "
                          f"at {rate:g} Hz; a replay keeps the logged rate")
    seed = session.get("seed")
    config = TrialConfig(plant=spec, out=out, duration_s=track.size / rate,
                         reference=session.get("reference"), controller=controller,
                         rate_hz=rate, plant_args=plant_args or {}, seed=seed,
                         settle_s=settle.size / rate, force=force)
    setup: dict = {}

    def build(plant_obj, ref):
        ctl, record = make_controller(controller, plant=plant_obj, reference=ref,
                                      settle_n=settle.size, model=model, options=options,
                                      twin=factory, tune_seed=None if seed is None else seed + 1)
        setup.update(record)
        return ctl

    extra = {"replay_of": {"path": str(log_path), "controller":
                           session.get("controller", {}).get("controller"),
                           "plant": session["plant"]["spec"]},
             "model": None if model is None else {"path": str(model_path),
                                                  "family": model.family,
                                                  "dataset": model.artifact["dataset"]["id"]}}
    summary = run_trial(config, build, plant_factory=factory, replayed=(settle, track),
                        on_progress=on_progress, session_extra={**extra, "setup": setup})
    summary.controller = {**summary.controller, "tuning": setup.get("tuning")}
    return summary
