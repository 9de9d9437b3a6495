"""Robust PID tuning on 2 cores: the ensemble tuner (linearisation, six members, margins, the
linear stage and the short stage on the twin) ≤ 10 s of CPU for a PID on `p753` at 10 kHz
tracking a 10 Hz sine, against the tuner before it (the twin's IAE alone, 121 closed-loop runs)
in the same process. CPU time (user + sys of this process) is what is budgeted: wall time on a
shared machine is the contention's, and both are printed."""

from __future__ import annotations

import resource
import time

import numpy as np

from workbench.composition import make_plant
from workbench.composition.controllers import sensor_noise_um
from workbench.loop import raised_cosine
from workbench.tuning.pid import autotune_pid, autotune_pid_iae


def _cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def _reference(rate: float = 10_000.0) -> tuple[np.ndarray, int]:
    t = np.arange(1, round(1.0 * rate) + 1) / rate
    track = 4 * np.sin(2 * np.pi * 10 * t - np.pi / 2) + 4
    n = round(0.2 * rate)  # a trial's settling: a 50 ms raised-cosine ramp from rest, a hold
    settle = raised_cosine(make_plant("p753").reset(2).displacement_um, float(track[0]), n,
                           round(0.05 * rate))
    return np.concatenate([settle, track]), settle.size


def _timed(fn) -> tuple[object, float, float]:
    cpu, wall = _cpu(), time.perf_counter()
    out = fn()
    return out, _cpu() - cpu, time.perf_counter() - wall


def robust_tuning() -> dict:
    ref, settle_n = _reference()
    twin = lambda: make_plant("p753")  # noqa: E731
    latency = twin().info.latency_s * 1e4
    noise = sensor_noise_um(twin().info)
    autotune_pid(twin, ref, seed=2, settle_n=settle_n, latency_periods=latency,
                 noise_um=noise)  # compile and warm the caches: not what a trial pays twice
    robust, cpu, wall = _timed(lambda: autotune_pid(twin, ref, seed=2, settle_n=settle_n,
                                                    latency_periods=latency, noise_um=noise))
    old, cpu0, wall0 = _timed(lambda: autotune_pid_iae(twin, ref, seed=2, settle_n=settle_n,
                                                       latency_periods=latency))
    return {"name": "robust PID tuning (p753, 10 kHz)", "value": cpu, "unit": "s CPU",
            "budget": "<= 10 s", "ok": cpu <= 10.0, "ratio": cpu0 / cpu,
            "baseline": f"IAE tuner ({old.evaluations} runs) {cpu0:.1f} s CPU; wall "
                        f"{wall:.1f} / {wall0:.1f} s; {robust.robust['twin_evaluations']} twin "
                        f"+ {robust.robust['linear_evaluations']} linear evaluations"}


BENCHMARKS = [robust_tuning]
