"""Offline replay: a logged trial's reference (and, for simulators, its seed) through another
controller, against a simulator or against an identified model as digital twin.

The replay is a trial like any other — same composition root, loop, log format and metrics —
whose session also says which log it replays. Against ``model:models/NAME`` the twin starts
from the logged trial's rest sample and is limited to the logged plant's command range.

A log is data, never a loader instruction: the plant a log names is rebuilt only when it is a
simulator preset or a model twin. A log recorded on a plugin (``py:``, which would import code)
or on a real device (``gcs:``, which would drive a port) needs the plant given explicitly.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from workbench.composition.plants import PlantSpec
from workbench.composition.request import Replayed, TrialRequest
from workbench.errors import ConfigError, LogFormatError
from workbench.logs import read_log
from workbench.trials import TrialSummary, run_trial


def logged_reference(log) -> tuple[np.ndarray, np.ndarray, tuple[float, float]]:
    """(settling, tracking) references [um] of a trial log and its rest (command [V],
    displacement [um])."""
    session = log.session
    if session.get("kind") != "trial":
        raise LogFormatError(f"{log.path} is a {session.get('kind', 'unknown')} log; replay "
                             "takes a trial log (`workbench trial … --out FILE.mcap`)")
    frame = log.frame()
    t = frame["t_ns"].to_numpy()
    ref = frame["reference"].to_numpy()
    phases = log.phases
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


def replay_request(log_path: Path, *, controller: str, out: Path, plant: str | None = None,
                   plant_args: dict | None = None, model: Path | None = None,
                   options: dict | None = None, force: bool = False) -> TrialRequest:
    """The `TrialRequest` that replays ``log_path`` through ``controller``: the logged plant
    (with its arguments and seed) unless ``plant`` names another."""
    log = read_log(log_path)
    settle, track, rest = logged_reference(log)
    session = log.session
    logged = session["plant"]
    rate = float(session["rate_hz"])
    spec = PlantSpec(plant or logged["spec"], {}, rate)
    if plant is None and (spec.runs_code or spec.live):
        raise ConfigError(f"{log_path} was recorded on {logged['spec']!r}; a log never decides to "
                          f"{'import code' if spec.runs_code else 'drive a device'}: pass --plant "
                          "(that plugin or port, if you trust it; or a preset or model:models/NAME)")
    args = plant_args if plant_args is not None else (
        logged.get("args", {}) if plant is None else {})
    spec = PlantSpec(spec.spec, dict(args), rate)
    replayed = Replayed(settle=settle, track=track, rest=rest,
                        command_range=tuple(logged["command_range_v"]),
                        reference=session.get("reference"),
                        of={"path": str(log_path), "plant": logged["spec"],
                            "controller": session.get("controller", {}).get("controller")})
    return TrialRequest(plant=spec, controller=controller, out=out, model=model,
                        options=dict(options or {}), seed=session.get("seed"), force=force,
                        duration_s=track.size / rate, settle_s=settle.size / rate,
                        replayed=replayed)


def run_replay(log_path: Path, *, controller: str, out: Path, plant: str | None = None,
               plant_args: dict | None = None, model: Path | None = None,
               options: dict | None = None, force: bool = False,
               resolve: Callable[[str], Path] = Path,
               on_progress: Callable | None = None) -> TrialSummary:
    """The ``workbench replay`` stage (see `replay_request`)."""
    request = replay_request(log_path, controller=controller, out=out, plant=plant,
                             plant_args=plant_args, model=model, options=options, force=force)
    return run_trial(request, resolve=resolve, on_progress=on_progress)
