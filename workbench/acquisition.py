"""Excite a plant and log it: the ``workbench acquire`` stage.

A log holds the whole session as the plant saw it: the rest state at t = 0, the settling phase
(a raised-cosine ramp to the excitation's first command, then a hold — no jump that would
excite the stage's dynamics or a model's extrapolation), then the excitation. The session
metadata gives each phase's time span.

Everything is validated before the output file is opened (plant, excitation against the
plant's limits, duration, rate, output path), so bad input never leaves a half-written log;
once the file is open, every exit path finishes it (`SessionWriter`).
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

from workbench.errors import ConfigError
from workbench.excitation import Excitation, Range, prepare, samples_for
from workbench.composition.plants import PlantSpec, build_plant
from workbench.logs import SessionWriter, prepare_output
from workbench.loop import block_samples, phase_spans, raised_cosine
from workbench.pacing import LoopTimer
from workbench.plants import Block
from workbench.plants.protocol import block_from_samples
from workbench.provenance import stamp
from workbench.signals import COMMAND, DISPLACEMENT, SAMPLE_TOPIC

RAMP_S = 0.1  # settling ramp: smooth for the stage (ms dynamics), short for a model to follow


@dataclass(frozen=True)
class AcquisitionConfig:
    plant: str
    excitation: Excitation
    duration_s: float
    out: Path
    rate_hz: float | None = None
    plant_args: dict[str, Any] = field(default_factory=dict)
    seed: int | None = None
    realtime: bool = False
    force: bool = False
    settle_s: float = 1.0  # ramp to the first command and hold it this long (logged)
    device_paced: bool = False  # a rig's own wave generator and data recorder


@dataclass
class AcquisitionSummary:
    path: Path
    samples: int  # every logged row: rest, settling, excitation
    excitation_samples: int
    duration_s: float  # of the excitation
    rate_hz: float
    elapsed_s: float
    command_range_v: tuple[float, float]
    displacement_range_um: tuple[float, float]
    clipped: int
    slew_limited: int
    file_bytes: int
    status: str = "completed"
    pacing: dict[str, float] | None = None

    def as_dict(self) -> dict[str, Any]:
        d = dict(self.__dict__)
        d["path"] = str(self.path)
        return d


class _Stats:
    def __init__(self, limits: Range):
        self.limits = limits
        self.samples = self.clipped = self.slew_limited = 0
        self.u = [math.inf, -math.inf]
        self.y = [math.inf, -math.inf]

    def add(self, requested: np.ndarray, block: Block) -> None:
        applied, y = block[COMMAND.name], block[DISPLACEMENT.name]
        clipped = np.clip(requested, self.limits.lo, self.limits.hi)
        self.clipped += int(np.count_nonzero(clipped != requested))
        self.slew_limited += int(np.count_nonzero(np.abs(applied - clipped) > 1e-6))  # µV: a rig rounds
        self.samples += applied.size
        self.u = [min(self.u[0], float(applied.min())), max(self.u[1], float(applied.max()))]
        self.y = [min(self.y[0], float(y.min())), max(self.y[1], float(y.max()))]


def acquire(config: AcquisitionConfig, *,
            on_block: Callable[[Block, int, int], None] | None = None) -> AcquisitionSummary:
    """Run ``config``; ``on_block(block, done, total)`` sees every block as it is logged
    (progress bars, live views)."""
    if not (math.isfinite(config.settle_s) and config.settle_s >= 0):
        raise ConfigError(f"--settle must be ≥ 0 s, got {config.settle_s}")
    plant = build_plant(PlantSpec(config.plant, dict(config.plant_args),
                                  None if config.device_paced else config.rate_hz))
    try:
        if config.device_paced:
            return _device_paced(config, plant, on_block)
        info = plant.info
        limits = Range(info.command_min_v, info.command_max_v)
        total = samples_for(info.rate_hz, config.duration_s)
        if config.settle_s > 0:  # the settling phase is rendered whole
            samples_for(info.rate_hz, config.settle_s, option="--settle")
        excitation = prepare(config.excitation, limits=limits, rate_hz=info.rate_hz,
                             duration_s=config.duration_s, seed=config.seed, plant=info.name)
        prepare_output(config.out, force=config.force)
        session = _session(config, info, excitation, total)
        with SessionWriter(config.out, session=session, force=config.force,
                           streams={SAMPLE_TOPIC: info.all_channels()}) as log:
            log.attach("config.json", json.dumps(_resolved(config, excitation), indent=1,
                                                  default=str).encode(), "application/json")
            summary = _run(config, plant, excitation, total, log, on_block)
            log.close("completed", **{k: v for k, v in summary.as_dict().items()
                                      if k not in ("path", "file_bytes", "status")})
        summary.file_bytes = config.out.stat().st_size
        return summary
    finally:
        plant.close()


def _device_paced(config: AcquisitionConfig, plant, on_block) -> AcquisitionSummary:
    """Upload the whole session (settling included) to the controller's wave generator, let
    it run at the servo rate (divided down to ``--rate``), download the record, log it."""
    import dataclasses

    if not hasattr(plant, "record_wave"):
        raise ConfigError(f"{config.plant} has no wave generator; --device-paced needs a "
                          "controller (--plant gcs:PORT)")
    servo = plant.servo_rate_hz()
    divisor = max(1, round(servo / config.rate_hz)) if config.rate_hz else 10
    info = dataclasses.replace(plant.info, rate_hz=servo / divisor, parameters={
        **plant.info.parameters, "paced": "device", "servo_rate_hz": servo,
        "divisor": divisor})
    limits = Range(info.command_min_v, info.command_max_v)
    total = samples_for(info.rate_hz, config.duration_s)
    excitation = prepare(config.excitation, limits=limits, rate_hz=info.rate_hz,
                         duration_s=config.duration_s, seed=config.seed, plant=info.name)
    prepare_output(config.out, force=config.force)
    commands = excitation.render(rate_hz=info.rate_hz, duration_s=config.duration_s,
                                 seed=config.seed)
    settle = _settle(info, float(commands[0]), config.settle_s, max(1, commands.size))
    started = time.perf_counter()
    rest = plant.reset(config.seed)
    block = plant.record_wave(np.concatenate(settle + [commands]), divisor=divisor)
    session = _session(config, info, excitation, total)
    with SessionWriter(config.out, session=session, force=config.force,
                       streams={SAMPLE_TOPIC: info.all_channels()}) as log:
        log.write(SAMPLE_TOPIC, block_from_samples([rest], info))
        step = block_samples(info.rate_hz, paced=False)
        n = block["t_ns"].size
        for i in range(0, n, step):
            part = {k: v[i:i + step] for k, v in block.items()}
            log.write(SAMPLE_TOPIC, part)
            if on_block is not None:
                on_block(part, min(i + step, n) + 1, n + 1)
        stats = _Stats(limits)
        m = min(total, n)  # the excitation is the record's tail
        stats.add(commands[commands.size - m:], {k: v[n - m:] for k, v in block.items()})
        summary = AcquisitionSummary(
            path=config.out, samples=n + 1, excitation_samples=total, duration_s=config.duration_s,
            rate_hz=info.rate_hz, elapsed_s=time.perf_counter() - started,
            command_range_v=tuple(stats.u), displacement_range_um=tuple(stats.y),
            clipped=stats.clipped, slew_limited=stats.slew_limited, file_bytes=0)
        log.close("completed", **{k: v for k, v in summary.as_dict().items()
                                  if k not in ("path", "file_bytes", "status")})
    summary.file_bytes = config.out.stat().st_size
    return summary


def _run(config, plant, excitation, total, log, on_block) -> AcquisitionSummary:
    """Log the rest state, the settling ramp and hold, then the excitation."""
    info = plant.info
    paced = config.realtime or not info.simulated  # a rig runs in real time anyway
    block_n = block_samples(info.rate_hz, paced=paced)
    source = excitation.source(rate_hz=info.rate_hz, duration_s=config.duration_s,
                               seed=config.seed)
    stats = _Stats(Range(info.command_min_v, info.command_max_v))
    started = time.perf_counter()
    timer = LoopTimer(round(block_n * info.period_ns)) if config.realtime else None
    rest = plant.reset(config.seed)
    rest_block = block_from_samples([rest], info)
    log.write(SAMPLE_TOPIC, rest_block)
    requested = source.take(block_n)
    settle = _settle(info, float(requested[0]), config.settle_s, block_n)
    planned = 1 + sum(c.size for c in settle) + total
    logged = 1
    if on_block is not None:
        on_block(rest_block, logged, planned)
    for chunk in settle:
        block = plant.simulate(chunk)
        log.write(SAMPLE_TOPIC, block)
        logged += chunk.size
        if on_block is not None:
            on_block(block, logged, planned)
        if timer is not None:
            timer.wait()
    while requested.size:
        block = plant.simulate(requested)
        log.write(SAMPLE_TOPIC, block)
        stats.add(requested, block)
        logged += requested.size
        if on_block is not None:
            on_block(block, logged, planned)
        if timer is not None:
            timer.wait()
        requested = source.take(block_n)
    return AcquisitionSummary(
        path=config.out, samples=logged, excitation_samples=stats.samples,
        duration_s=stats.samples / info.rate_hz,
        rate_hz=info.rate_hz, elapsed_s=time.perf_counter() - started,
        command_range_v=tuple(stats.u), displacement_range_um=tuple(stats.y),
        clipped=stats.clipped, slew_limited=stats.slew_limited, file_bytes=0,
        pacing=timer.stats() if timer else None)


def _settle(info, first_v: float, settle_s: float, block_n: int) -> list[np.ndarray]:
    """Commands that bring the plant from rest to the first excitation value (raised-cosine
    ramp over up to RAMP_S) and hold it, so creep and transients settle before the excitation."""
    total = round(settle_s * info.rate_hz)
    commands = raised_cosine(info.rest_v, first_v, total, min(round(RAMP_S * info.rate_hz),
                                                              total // 2))
    return [commands[i:i + block_n] for i in range(0, total, block_n)]


def _resolved(config: AcquisitionConfig, excitation: Excitation) -> dict:
    """The acquisition as one would re-run it: every option, the excitation after scaling."""
    return {"plant": config.plant, "plant_args": config.plant_args, "rate_hz": config.rate_hz,
            "excitation": excitation.describe(), "duration_s": config.duration_s,
            "seed": config.seed, "realtime": config.realtime, "settle_s": config.settle_s}


def _session(config: AcquisitionConfig, info, excitation: Excitation, total: int) -> dict:
    if config.seed is not None and (not isinstance(config.seed, int) or config.seed < 0):
        raise ConfigError(f"--seed must be a non-negative integer, got {config.seed}")
    return {
        "kind": "acquisition",
        "plant": info.record(config.plant, config.plant_args),
        "excitation": excitation.describe(),
        "seed": config.seed,
        "rate_hz": info.rate_hz,
        "period_ns": info.period_ns,
        "duration_s": config.duration_s,
        "samples_planned": total,
        "realtime": config.realtime,
        "settle_s": config.settle_s,
        "phases_ns": phase_spans(info.period_ns, round(config.settle_s * info.rate_hz), total,
                                 "excitation"),
        "units": {c.name: c.unit for c in info.all_channels()},
        **stamp(),
    }

