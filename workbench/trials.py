"""Closed-loop trials: a controller drives a plant at a fixed rate; every trial is a session log.

The loop is the same for a live trial, offline replay and the PID tuner (`closed_loop`). Each
period k: the controller gets the reference preview r(k…) and the latest measurement y(k−1)
and returns u(k); a safety clamp (the plant's range and slew limit, finite values only) is
applied independently of the controller; the plant holds u(k) for one period and returns
y(k). A trial log starts with the plant at rest, then a settling phase in which the reference
ramps smoothly from the rest position to its first value, then the tracking phase that the
metrics score.

Nothing is lost on a bad ending: Ctrl-C, SIGTERM, a controller exception or the divergence
detector (the tracking error beyond a bound for a sustained time, or a non-finite value)
ramp the command to the plant's rest value within its slew limit, log that ramp, and finish
the log with the status (``interrupted``, ``failed``, ``diverged``).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from workbench.control import TRACKS
from workbench.control.base import Controller, Limits
from workbench.errors import ConfigError
from workbench.logs import SessionWriter, prepare_output
from workbench.metrics import TrackingAccumulator
from workbench.pacing import LoopTimer
from workbench.plants import make_plant
from workbench.provenance import stamp
from workbench.signals import DISPLACEMENT, REFERENCE, SAMPLE_TOPIC, T_NS, Channel, Role

BLOCK_S = 0.1
RAMP_S = 0.05  # settling: raised-cosine ramp of the reference to its first value
SAFE_RAMP_S = 0.01  # a safe stop brings the command to rest over at least this long
COMPUTE = Channel("ctl.compute_us", "us", Role.STATE, "wall-clock time of the controller's step")


class Diverged(Exception):
    pass


@dataclass(frozen=True)
class Divergence:
    """Stop when |r − y| > ``bound`` for ``samples`` periods in a row, or on NaN/inf."""

    bound: float
    samples: int

    @classmethod
    def for_reference(cls, ref: np.ndarray, rate_hz: float, bound: float | None = None, *,
                      slack_um: float = 1.0) -> Divergence:
        """Default bound: the reference's span plus ``slack_um`` (a controller's own
        ``divergence_slack_um``: a stick–slip stage drags its end-effector a stroke back)."""
        span = float(np.ptp(ref)) if ref.size else 0.0
        return cls(bound if bound is not None else span + slack_um,
                   max(1, round(0.005 * rate_hz)))


@dataclass
class LoopResult:
    columns: dict[str, np.ndarray]
    status: str = "completed"
    reason: str = ""
    overruns: int = 0


def tracked_channel(controller) -> str:
    """The channel a controller makes follow the reference: the stack's displacement, or
    (stick–slip) the end-effector's."""
    return getattr(controller, "tracks", DISPLACEMENT.name)


def closed_loop(plant, controller: Controller, reference: np.ndarray, *, seed: int | None,
                divergence: Divergence | None = None, on_block: Callable | None = None,
                realtime: bool = False, keep: bool = True) -> LoopResult:
    """Run ``controller`` on ``plant`` for every value of ``reference`` (r(1), r(2), …).

    Returns the columns of every sample including the rest sample at t = 0 (whose reference
    is the rest measurement). ``on_block(columns_of_block)`` is called per block (logging,
    progress); with ``keep`` False the columns are not accumulated (long logged trials).
    """
    info = plant.info
    limits = Limits.of(info)
    n = reference.size
    preview = max(1, int(controller.preview))
    padded = np.concatenate([reference, np.full(preview, reference[-1] if n else 0.0)])
    names = [c.name for c in info.all_channels()] + [REFERENCE.name] + \
        [c.name for c in controller.channels] + [COMPUTE.name]
    row = _Row(info, controller)
    block_n = max(1, round((0.01 if realtime else BLOCK_S) * info.rate_hz))
    blocks: list[dict[str, np.ndarray]] = []
    tracked = tracked_channel(controller)
    observe = getattr(controller, "observe", None)  # a controller that needs every channel
    rest = plant.reset(seed)
    y = rest.displacement_um if tracked == DISPLACEMENT.name else rest.states[tracked]
    if observe is not None:
        observe(rest)
    controller.reset(measurement=y, command=rest.command_v)
    buf: list[tuple] = [row(rest, y, 0.0)]  # rows in `names` order
    u_prev = rest.command_v
    timer = LoopTimer(info.period_ns) if realtime else None
    result = LoopResult({})
    above = 0

    def flush():
        nonlocal buf
        if not buf:
            return
        values = np.array(buf, dtype=np.float64)
        block = {name: values[:, i] for i, name in enumerate(names)}
        block[T_NS.name] = np.array([r[0] for r in buf], dtype=np.int64)  # exact ns
        if on_block is not None:
            on_block(block)
        if keep:
            blocks.append(block)
        buf = []

    k = 0
    try:
        for k in range(n):
            t0 = time.perf_counter()
            u = controller.step(reference=padded[k:k + preview], measurement=y)
            dt_us = (time.perf_counter() - t0) * 1e6
            if not math.isfinite(u):
                raise Diverged(f"the controller returned {u} at sample {k + 1}")
            u = limits.clamp(u, u_prev)
            s = plant.step(u)
            y = s.displacement_um if tracked == DISPLACEMENT.name else s.states[tracked]
            u_prev = s.command_v
            if observe is not None:
                observe(s)
            buf.append(row(s, reference[k], dt_us))
            if divergence is not None:
                e = abs(reference[k] - y)
                above = above + 1 if not e <= divergence.bound else 0
                if above >= divergence.samples:
                    raise Diverged(f"|r − y| stayed above {divergence.bound:.4g} um for "
                                   f"{divergence.samples} samples (at t = {s.t_ns / 1e9:.4f} s)")
            if len(buf) >= block_n:
                flush()
            if timer is not None and timer.wait():
                result.overruns += 1
    except Diverged as exc:
        result.status, result.reason = "diverged", str(exc)
    except KeyboardInterrupt:
        result.status, result.reason = "interrupted", "Ctrl-C or SIGTERM"
    except Exception as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        result.status, result.reason = "failed", f"{type(exc).__name__}: {first}"
    if result.status != "completed":
        try:
            _safe_stop(plant, info, limits, u_prev, buf, row)
        except Exception as exc:  # the plant itself is gone (a rig unplugged): log what we have
            result.reason += f"; no safe stop possible: {type(exc).__name__}: {exc}"
    flush()
    if keep and blocks:
        result.columns = {key: np.concatenate([b[key] for b in blocks]) for key in names}
    return result


class _Row:
    """One sample as a tuple in the log's column order (a dict per sample costs 20 % of a
    fast loop): the plant's channels, the reference, the controller's internals, its time."""

    def __init__(self, info, controller):
        self.states = [c.name for c in info.channels]
        self.keys = [c.name[4:] for c in controller.channels]
        self.internals = controller.internals

    def __call__(self, sample, reference, dt_us) -> tuple:
        st, it = sample.states, self.internals
        return (sample.t_ns, sample.command_v, sample.displacement_um,
                *[st.get(n, 0.0) for n in self.states], float(reference),
                *[it.get(k, 0.0) for k in self.keys], dt_us)


def _safe_stop(plant, info, limits, u, buf, row) -> None:
    """Bring the command to the rest value within the slew limit, logging every sample."""
    n = max(round(SAFE_RAMP_S * info.rate_hz), 1)
    target, last = info.rest_v, u
    for i in range(1, n + 1):
        want = u + (target - u) * (1 - math.cos(math.pi * i / n)) / 2
        step = plant.step(limits.clamp(want, last))
        buf.append(row(step, math.nan, 0.0))
        last = step.command_v
    while abs(last - target) > 1e-9:  # slew-limited: keep going
        step = plant.step(limits.clamp(target, last))
        buf.append(row(step, math.nan, 0.0))
        last = step.command_v


def settling(rest_y: float, first: float, settle_s: float, rate_hz: float) -> np.ndarray:
    """The settling phase's reference: a raised-cosine ramp from rest, then a hold."""
    total = round(settle_s * rate_hz)
    ramp_n = min(round(RAMP_S * rate_hz), total)
    ramp = rest_y + (first - rest_y) * (1 - np.cos(np.pi * np.arange(1, ramp_n + 1)
                                                   / max(ramp_n, 1))) / 2
    return np.concatenate([ramp, np.full(total - ramp_n, first)])


@dataclass(frozen=True)
class TrialConfig:
    plant: str
    out: Path
    duration_s: float
    reference: Any  # ReferenceSpec
    controller: str
    rate_hz: float | None = None
    plant_args: dict[str, Any] = field(default_factory=dict)
    seed: int | None = None
    settle_s: float = 0.2
    realtime: bool = False
    force: bool = False
    divergence_um: float | None = None


@dataclass
class TrialSummary:
    path: Path
    status: str
    reason: str
    metrics: dict[str, float]
    metrics_true: dict[str, float] | None
    samples: int
    tracking_samples: int
    rate_hz: float
    elapsed_s: float
    overruns: int
    compute_us: dict[str, float]
    controller: dict[str, Any]

    def as_dict(self) -> dict[str, Any]:
        d = dict(self.__dict__)
        d["path"] = str(self.path)
        return d


def phases(rate_hz: float, period_ns: int, n_settle: int, n_track: int) -> dict[str, list[int]]:
    return {"rest": [0, 0], "settle": [period_ns, n_settle * period_ns] if n_settle else [],
            "tracking": [(n_settle + 1) * period_ns, (n_settle + n_track) * period_ns]}


def run_trial(config: TrialConfig, make_controller: Callable, *, reachable=None,
              on_progress: Callable[[int, int], None] | None = None,
              session_extra: dict | None = None, plant_factory: Callable | None = None,
              replayed: tuple[np.ndarray, np.ndarray] | None = None,
              on_block: Callable | None = None) -> TrialSummary:
    """Run one logged trial. ``make_controller(plant, reference)`` builds the controller
    (it may tune itself on the full reference first). ``plant_factory()`` replaces the plant
    spec (a digital twin); ``replayed`` = (settling, tracking) references taken from a log;
    ``on_block(columns)`` sees every block as it is logged (a live view)."""
    from workbench.references import render

    if not (math.isfinite(config.settle_s) and config.settle_s >= 0):
        raise ConfigError(f"--settle must be ≥ 0 s, got {config.settle_s}")
    plant = plant_factory() if plant_factory else make_plant(
        config.plant, args=config.plant_args, rate_hz=config.rate_hz)
    try:
        info = plant.info
        prepare_output(config.out, force=config.force)
        rest = plant.reset(config.seed)
        tracked = TRACKS.get(config.controller, DISPLACEMENT.name)
        if tracked != DISPLACEMENT.name and tracked not in rest.states:
            raise ConfigError(f"the {config.controller} controller positions the {tracked}, "
                              f"which {info.name} does not measure (it has "
                              f"{', '.join(rest.states) or 'only the displacement'})")
        start = rest.displacement_um if tracked == DISPLACEMENT.name else rest.states[tracked]
        if replayed is not None:
            settle, track = replayed
        else:
            track = render(config.reference, rate_hz=info.rate_hz,
                           duration_s=config.duration_s, seed=config.seed,
                           start=start, reachable=reachable)
            settle = settling(start, float(track[0]), config.settle_s, info.rate_hz)
        reference = np.concatenate([settle, track])
        controller = make_controller(plant, reference)
        divergence = Divergence.for_reference(
            reference, info.rate_hz, config.divergence_um,
            slack_um=getattr(controller, "divergence_slack_um", 1.0))
        channels = (*info.all_channels(), REFERENCE, *controller.channels, COMPUTE)
        session = trial_session(config, info, controller, settle.size, track.size,
                                {"tracks": tracked, **(session_extra or {})})
        started = time.perf_counter()
        total = reference.size + 1
        with SessionWriter(config.out, session=session, force=config.force,
                           streams={SAMPLE_TOPIC: channels}) as log:
            log.attach("config.json", json.dumps(session, indent=1, default=str).encode(),
                       "application/json")
            done = 0
            acc = TrackingAccumulator(info.rate_hz)
            truth = f"true_{tracked}"
            first, last = 1 + settle.size, 1 + settle.size + track.size

            def logged(block):
                nonlocal done
                log.write(SAMPLE_TOPIC, block)
                if on_block is not None:
                    on_block(block)
                lo, hi = max(first - done, 0), min(last - done, block[T_NS.name].size)
                if hi > lo:
                    acc.add(block[REFERENCE.name][lo:hi], block[tracked][lo:hi],
                            block[truth][lo:hi] if truth in block else None,
                            block[COMPUTE.name][lo:hi])
                done += block[T_NS.name].size
                if on_progress is not None:
                    on_progress(min(done, total), total)

            result = closed_loop(plant, controller, reference, seed=config.seed,
                                 divergence=divergence, on_block=logged,
                                 realtime=config.realtime, keep=False)
            summary = summarise(config.out, result, acc, done, info.rate_hz,
                                time.perf_counter() - started, controller)
            log.close(result.status, **{k: v for k, v in summary.as_dict().items()
                                        if k not in ("path", "status")})
        if result.status == "interrupted":
            raise KeyboardInterrupt
        return summary
    finally:
        plant.close()


def summarise(path, result: LoopResult, acc: TrackingAccumulator, samples: int,
              rate_hz: float, elapsed: float, controller) -> TrialSummary:
    metrics = acc.result()
    compute = ({"p50": acc.percentile(50), "p99": acc.percentile(99),
                "max": acc.percentile(100)} if metrics["samples"] else {})
    return TrialSummary(path=Path(path), status=result.status, reason=result.reason,
                        metrics=metrics,
                        metrics_true=acc.true.result() if acc.true is not None else None,
                        samples=samples, tracking_samples=metrics["samples"], rate_hz=rate_hz,
                        elapsed_s=elapsed, overruns=result.overruns, compute_us=compute,
                        controller=controller.describe())


def trial_session(config: TrialConfig, info, controller, n_settle: int, n_track: int,
                  extra: dict) -> dict:
    return {
        "kind": "trial",
        "plant": info.record(config.plant, config.plant_args),
        "reference": config.reference.describe() if hasattr(config.reference, "describe")
        else config.reference,
        "controller": controller.describe(),
        "seed": config.seed, "rate_hz": info.rate_hz, "duration_s": config.duration_s,
        "settle_s": config.settle_s, "realtime": config.realtime,
        "phases_ns": phases(info.rate_hz, info.period_ns, n_settle, n_track),
        **extra, **stamp(),
    }


def run_controlled_trial(*, plant: str, controller: str, reference, duration_s: float,
                         out: Path, plant_args: dict | None = None, rate_hz: float | None = None,
                         model: Path | None = None, options: dict | None = None,
                         settle_s: float = 0.2, seed: int | None = None, force: bool = False,
                         realtime: bool = False, divergence_um: float | None = None,
                         on_progress: Callable | None = None,
                         on_block: Callable | None = None,
                         backend: Callable[[Controller], Controller] | None = None
                         ) -> TrialSummary:
    """The ``workbench trial`` stage: load the model, build (and tune) the controller, run.
    ``backend(controller)`` replaces the built controller by a twin (``--backend c``)."""
    from workbench.control import make_controller
    from workbench.excitation import Range
    from workbench.models.artifacts import load

    loaded = load(model) if model is not None else None
    reachable = None
    if loaded is not None:
        lo_hi = loaded.artifact["dataset"].get("ranges", {}).get("displacement")
        if lo_hi:
            reachable = Range(*lo_hi)
    config = TrialConfig(plant=plant, out=out, duration_s=duration_s, reference=reference,
                         controller=controller, rate_hz=rate_hz, plant_args=plant_args or {},
                         seed=seed, settle_s=settle_s, realtime=realtime, force=force,
                         divergence_um=divergence_um)
    setup: dict = {}

    def build(plant_obj, ref):
        def twin():
            if plant_obj.info.simulated:  # another instance of the simulator
                return make_plant(plant, args=plant_args, rate_hz=rate_hz)
            from workbench.twin import ModelPlant  # a real stage: tune on its model, not on it
            info = plant_obj.info
            return ModelPlant(loaded, name=f"model twin of {plant}",
                              rest=(info.rest_v, float(ref[0])),
                              command_range=(info.command_min_v, info.command_max_v))
        if not plant_obj.info.simulated and loaded is None:
            twin = None
        ctl, record = make_controller(controller, plant=plant_obj, reference=ref,
                                      settle_n=round(settle_s * plant_obj.info.rate_hz),
                                      model=loaded, options=options, twin=twin,
                                      tune_seed=None if seed is None else seed + 1)
        setup.update(record)
        return backend(ctl) if backend is not None else ctl

    extra = {"model": None if loaded is None else {"path": str(model),
                                                   "family": loaded.family,
                                                   "dataset": loaded.artifact["dataset"]["id"]}}
    summary = run_trial(config, build, reachable=reachable, on_progress=on_progress,
                        session_extra={**extra, "setup": setup}, on_block=on_block)
    summary.controller = {**summary.controller, "tuning": setup.get("tuning")}
    return summary
