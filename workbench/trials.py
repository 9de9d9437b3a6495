"""Closed-loop trials: a `TrialRequest` in, a session log and its summary out.

This is the composition root's last step for `trial`, `replay` and `compare` alike: load the
model, build the plant through the one plant table, the twin a tuner runs on (another
simulator instance, or the model of a real stage), the tuned controller, then run the loop
(`workbench.loop`) and log every sample. A trial log starts with the plant at rest, then a
settling phase in which the reference ramps smoothly from the rest position to its first value,
then the tracking phase that the metrics score.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from workbench.composition.controllers import BuildContext, build_controller, entry
from workbench.composition.latency import ReadingLatency, reading_latency
from workbench.composition.plants import MODEL, build_plant
from workbench.composition.request import TrialRequest
from workbench.errors import ConfigError
from workbench.logs import SessionWriter, prepare_output
from workbench.loop import COMPUTE, Divergence, LoopResult, closed_loop, phase_spans, settling
from workbench.metrics import ReadingInstants, TrackingAccumulator
from workbench.provenance import stamp
from workbench.signals import DISPLACEMENT, REFERENCE, SAMPLE_TOPIC, T_NS

ENVELOPE_FLOOR = 0.1  # a growing oscillation stops a trial once past this share of the bound


@dataclass
class TrialSummary:
    """What a trial reports: its log, how it ended, the metrics of the tracking phase on the
    measured (and, where the plant knows it, the true) position, timings, the controller.
    The measured metrics compare each reading with the reference at the instant it measured
    (``reading_latency``: how late the readings are, and where that figure comes from)."""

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
    reading_latency: dict[str, Any] | None = None

    def as_dict(self) -> dict[str, Any]:
        d = dict(self.__dict__)
        d["path"] = str(self.path)
        return d


@dataclass
class _Built:
    """A run's parts, built from its request."""

    plant: Any
    controller: Any
    settle: np.ndarray
    track: np.ndarray
    model: Any
    tuning: dict | None
    latency: ReadingLatency


def run_trial(request: TrialRequest, *, resolve: Callable[[str], Path] = Path,
              on_progress: Callable[[int, int], None] | None = None,
              on_block: Callable | None = None) -> TrialSummary:
    """Run one logged trial.

    Parameters
    ----------
    request : TrialRequest
        The run.
    resolve : callable
        The workspace's input rule for model folders a spec or option names.
    on_progress : callable, optional
        ``on_progress(done, total)`` samples.
    on_block : callable, optional
        Sees every block of columns as it is logged (a live view).
    """
    if not (math.isfinite(request.settle_s) and request.settle_s >= 0):
        raise ConfigError(f"--settle must be ≥ 0 s, got {request.settle_s}")
    model = _load(request.model) if request.model is not None else None
    plant = _plant(request, resolve)
    try:
        built = _build(request, plant, model, resolve)
        return _run(request, built, on_progress, on_block)
    finally:
        plant.close()


def _load(path: Path):
    from workbench.models.artifacts import load

    return load(path)


def _plant(request: TrialRequest, resolve):
    replayed = request.replayed
    twin_of_log = replayed is not None and request.plant.door == MODEL
    plant = build_plant(request.plant, resolve=resolve,
                        rest=replayed.rest if twin_of_log else None,
                        command_range=replayed.command_range if twin_of_log else None)
    rate = request.plant.rate_hz
    # Periods are whole nanoseconds: 3000 Hz runs at 3000.003 Hz, which is the rate asked for.
    if rate is not None and not math.isclose(plant.info.rate_hz, rate, rel_tol=1e-4):
        plant.close()
        raise ConfigError(f"{request.plant.spec} runs at {plant.info.rate_hz:g} Hz, not the "
                          f"{rate:g} Hz asked for (a replay keeps the logged rate)")
    return plant


def _build(request: TrialRequest, plant, model, resolve) -> _Built:
    """Check the output, render the reference from the rest position, build the controller."""
    info = plant.info
    prepare_output(request.out, force=request.force)
    rest = plant.reset(request.seed)
    tracked = entry(request.controller).tracks
    if tracked != DISPLACEMENT.name and tracked not in rest.states:
        raise ConfigError(f"the {request.controller} controller positions the {tracked}, "
                          f"which {info.name} does not measure (it has "
                          f"{', '.join(rest.states) or 'only the displacement'})")
    start = rest.displacement_um if tracked == DISPLACEMENT.name else rest.states[tracked]
    if request.replayed is not None:
        settle, track = request.replayed.settle, request.replayed.track
    else:
        track = _render(request, info, start, model)
        settle = settling(start, float(track[0]), request.settle_s, info.rate_hz)
    reference = np.concatenate([settle, track])
    latency = reading_latency(info, model, tracked)
    ctx = BuildContext(plant=plant, reference=reference, latency_periods=latency.periods(
                       info.rate_hz),
                       settle_n=round(request.settle_s * info.rate_hz) if request.replayed is None
                       else settle.size, model=model, options=dict(request.options),
                       twin=_twin(request, plant, model, reference, resolve),
                       tune_seed=None if request.seed is None else request.seed + 1,
                       load=lambda p: _load(resolve(p)),
                       model_residual_um=_residual(request.model, model))
    controller = build_controller(request.controller, ctx)
    if request.backend == "c":
        from workbench.export.backend import c_controller

        controller = c_controller(controller)
    elif request.backend != "numba":
        raise ConfigError(f"--backend {request.backend!r}: numba or c")
    return _Built(plant, controller, settle, track, model, ctx.tuning, latency)


def _residual(path: Path | None, model) -> float | None:
    """The model's free-run error on its validation split [um] (its training report), what a
    robust tuner puts on its twins as noise; None when it does not say."""
    if path is None or model is None:
        return None
    try:
        report = json.loads((Path(path) / "report.json").read_text())
    except (OSError, ValueError):
        return None
    value = report.get("best_val_free_run_rmse") if isinstance(report, dict) else None
    ok = isinstance(value, (int, float)) and math.isfinite(value) and value >= 0
    return float(value) if ok else None


def _render(request: TrialRequest, info, start: float, model) -> np.ndarray:
    from workbench.excitation import Range
    from workbench.references import render

    reachable = None
    if model is not None:
        lo_hi = model.artifact["dataset"].get("ranges", {}).get("displacement")
        if lo_hi:
            reachable = Range(*lo_hi)
    return render(request.reference, rate_hz=info.rate_hz, duration_s=request.duration_s,
                  seed=request.seed, start=start, reachable=reachable)


def _twin(request: TrialRequest, plant, model, reference, resolve) -> Callable | None:
    """What a tuner runs on: another instance of a simulated plant (a twin of the log's own
    for a replayed model twin), or for a real stage the model — never the stage itself."""
    info = plant.info
    if info.simulated:
        replayed = request.replayed
        twin_of_log = replayed is not None and request.plant.door == MODEL
        return lambda: build_plant(request.plant, resolve=resolve,
                                   rest=replayed.rest if twin_of_log else None,
                                   command_range=replayed.command_range if twin_of_log
                                   else None)
    if model is None:
        return None

    def model_twin():
        from workbench.models.twin import ModelPlant

        return ModelPlant(model, name=f"model twin of {request.plant.spec}",
                          rest=(info.rest_v, float(reference[0])),
                          command_range=(info.command_min_v, info.command_max_v))
    return model_twin


def _run(request: TrialRequest, built: _Built, on_progress, on_block) -> TrialSummary:
    """Run the loop into the session log and summarise the tracking phase."""
    plant, controller = built.plant, built.controller
    info = plant.info
    reference = np.concatenate([built.settle, built.track])
    divergence = Divergence.for_reference(reference, info.rate_hz, request.divergence_um,
                                          slack_um=controller.divergence_slack_um)
    if controller.oscillation_check:
        divergence = divergence.with_envelope(rate_hz=info.rate_hz,
                                              floor_um=ENVELOPE_FLOOR * divergence.bound)
    channels = (*info.all_channels(), REFERENCE, *controller.channels, COMPUTE)
    session = trial_session(request, info, built)
    started = time.perf_counter()
    with SessionWriter(request.out, session=session, force=request.force,
                       streams={SAMPLE_TOPIC: channels}) as log:
        log.attach("config.json", json.dumps(session, indent=1, default=str).encode(),
                   "application/json")
        scorer = _Scorer(log, built, info.rate_hz, controller.tracks, reference.size + 1,
                         on_progress, on_block)
        result = closed_loop(plant, controller, reference, seed=request.seed,
                             divergence=divergence, on_block=scorer, realtime=request.realtime,
                             keep=False)
        summary = summarise(request.out, result, scorer.acc, scorer.done, info.rate_hz,
                            time.perf_counter() - started, controller, built.tuning,
                            built.latency.as_dict(info.rate_hz))
        log.close(result.status, **{k: v for k, v in summary.as_dict().items()
                                    if k not in ("path", "status")})
    summary.path = log.written  # a failed or interrupted trial's log keeps its partial name
    if result.status == "interrupted":
        raise KeyboardInterrupt
    return summary


class _Scorer:
    """Logs each block, scores its tracking-phase samples, reports progress."""

    def __init__(self, log, built: _Built, rate_hz: float, tracked: str, total: int,
                 on_progress, on_block):
        self.log, self.tracked, self.total = log, tracked, total
        self.on_progress, self.on_block = on_progress, on_block
        self.acc = TrackingAccumulator(rate_hz)
        self.instants = ReadingInstants(built.latency.periods(rate_hz))
        self.first = 1 + built.settle.size
        self.last = self.first + built.track.size
        self.done = 0

    def __call__(self, block) -> None:
        self.log.write(SAMPLE_TOPIC, block)
        if self.on_block is not None:
            self.on_block(block)
        lo = max(self.first - self.done, 0)
        hi = min(self.last - self.done, block[T_NS.name].size)
        truth = f"true_{self.tracked}"
        aimed = self.instants(block[REFERENCE.name])  # r at the instants the readings measured
        if hi > lo:
            self.acc.add(block[REFERENCE.name][lo:hi], block[self.tracked][lo:hi],
                         block[truth][lo:hi] if truth in block else None,
                         block[COMPUTE.name][lo:hi], aimed=aimed[lo:hi])
        self.done += block[T_NS.name].size
        if self.on_progress is not None:
            self.on_progress(min(self.done, self.total), self.total)


def summarise(path, result: LoopResult, acc: TrackingAccumulator, samples: int,
              rate_hz: float, elapsed: float, controller, tuning: dict | None,
              latency: dict | None = None) -> TrialSummary:
    """The summary of a finished loop from its accumulated metrics."""
    metrics = acc.result()
    compute = ({"p50": acc.percentile(50), "p99": acc.percentile(99),
                "max": acc.percentile(100)} if metrics["samples"] else {})
    return TrialSummary(path=Path(path), status=result.status, reason=result.reason,
                        metrics=metrics,
                        metrics_true=acc.true.result() if acc.true is not None else None,
                        samples=samples, tracking_samples=metrics["samples"], rate_hz=rate_hz,
                        elapsed_s=elapsed, overruns=result.overruns, compute_us=compute,
                        controller={**controller.describe(), "tuning": tuning},
                        reading_latency=latency)


def trial_session(request: TrialRequest, info, built: _Built) -> dict:
    """The session record of a trial log (docs/log-format.md)."""
    replayed, model = request.replayed, built.model
    reference = replayed.reference if replayed is not None else (
        request.reference.describe() if hasattr(request.reference, "describe")
        else request.reference)
    extra: dict[str, Any] = {}
    if replayed is not None:
        extra["replay_of"] = replayed.of
    extra["model"] = None if model is None else {
        "path": str(request.model), "family": model.family,
        "dataset": model.artifact["dataset"]["id"]}
    return {
        "kind": "trial",
        "plant": info.record(request.plant.spec, request.plant.args),
        "reference": reference,
        "controller": built.controller.describe(),
        "seed": request.seed, "rate_hz": info.rate_hz,
        "duration_s": built.track.size / info.rate_hz if replayed is not None
        else request.duration_s,
        "settle_s": built.settle.size / info.rate_hz if replayed is not None
        else request.settle_s,
        "realtime": request.realtime,
        "phases_ns": phase_spans(info.period_ns, built.settle.size, built.track.size,
                                 "tracking"),
        "tracks": built.controller.tracks, **extra,
        "reading_latency": built.latency.as_dict(info.rate_hz),
        "setup": {"name": request.controller, "tuning": built.tuning}, **stamp(),
    }
