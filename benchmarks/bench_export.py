"""Export budgets: the exported C NMPC-LM step at the paper's settings (q = 5, N2 = 7, ρ = 50,
≤ 5 iterations, filtered state) p99 ≤ 10 µs and p50 ≤ 5 µs measured inside C (a replay loop
compiled with the export, `host/wb_host.c`), against the numba step in the same run; the same
C step through the cffi binding, as `trial --backend c` calls it; `workbench export` of that
NMPC (generate, compile, verify 10,000 steps) ≤ 10 s. Times are wall clock on a shared
machine: each replay is deterministic, so it is repeated and every step's time is the
minimum over the repetitions (what the step costs when nothing preempts it); the CPU time of
one C replay is printed beside them. The replay's conditioning, beside: how far the numba
NMPC's own commands move when one recorded measurement changes by 1e-13 µm — what any C that
is not numba's bit for bit would have to stay under the verification's 1e-9 with."""

from __future__ import annotations

import functools
import tempfile
import time
from pathlib import Path

import numpy as np

from bench_control import _model
from workbench.composition.controllers import sensor_noise_um
from workbench.control.base import Limits
from workbench.control.nmpc import NmpcConfig, NmpcController
from workbench.export import verify as V
from workbench.export.backend import c_controller

STEPS = 5000


@functools.cache
def _setup():
    from workbench.composition import make_plant

    model = _model(5)
    plant = make_plant("p753")
    ctl = NmpcController(model, Limits.of(plant.info),
                         NmpcConfig(rho=50.0, noise_um=sensor_noise_um(plant.info)))
    rest = plant.reset(3)
    t = np.arange(1, STEPS + 64) / 1e4
    reference = 4 * np.sin(2 * np.pi * 10 * t - np.pi / 2) + 4 + rest.displacement_um
    rec = V.trial_record(ctl, plant, reference, seed=3, steps=STEPS, source={})
    return model, plant, ctl, rec


def _numba_us(ctl, rec) -> np.ndarray:
    ctl.reset(measurement=rec.rest[0], command=rec.rest[1])
    out = np.empty(rec.steps)
    p = ctl.preview
    for k in range(rec.steps):
        t0 = time.perf_counter()
        ctl.step(reference=rec.reference[k:k + p], measurement=float(rec.measurement[k]))
        out[k] = time.perf_counter() - t0
    return out * 1e6


def _cffi_us(twin, rec) -> np.ndarray:
    twin.reset(measurement=rec.rest[0], command=rec.rest[1])
    out = np.empty(rec.steps)
    p = twin.preview
    for k in range(rec.steps):
        t0 = time.perf_counter()
        twin.step(reference=rec.reference[k:k + p], measurement=float(rec.measurement[k]))
        out[k] = time.perf_counter() - t0
    return out * 1e6


def c_nmpc_step(repeats: int = 5) -> list[dict]:
    """The C step inside C, the C step through cffi, the numba step: same controller, same
    recorded inputs (the first 500 steps — the settling ramp — left out of the percentiles)."""
    model, plant, ctl, rec = _setup()
    twin = c_controller(ctl)
    cpu0 = time.process_time()
    runs = [V.c_commands(twin._binding, rec)[1] for _ in range(repeats)]
    cpu_us = (time.process_time() - cpu0) / rec.steps / repeats * 1e6
    inside = np.min(runs, axis=0)[500:] / 1e3
    numba = np.min([_numba_us(ctl, rec) for _ in range(3)], axis=0)[500:]
    via = np.min([_cffi_us(twin, rec) for _ in range(3)], axis=0)[500:]
    p50, p99 = float(np.percentile(inside, 50)), float(np.percentile(inside, 99))
    n50, n99 = float(np.percentile(numba, 50)), float(np.percentile(numba, 99))
    f50, f99 = float(np.percentile(via, 50)), float(np.percentile(via, 99))
    return [
        {"name": "C NMPC-LM step p99 (q=5, N2=7, rho=50)", "value": p99, "unit": "us",
         "budget": "<= 10 us", "ok": p99 <= 10, "ratio": n99 / p99,
         "baseline": f"numba step p99 {n99:.1f} us (same run)"},
        {"name": "C NMPC-LM step p50 (inside C)", "value": p50, "unit": "us",
         "budget": "<= 5 us", "ok": p50 <= 5, "ratio": n50 / p50,
         "baseline": f"numba p50 {n50:.1f} us; C replay CPU {cpu_us:.2f} us/step"},
        {"name": "C NMPC-LM step p50 via cffi", "value": f50, "unit": "us", "budget": "—",
         "ok": True, "ratio": n50 / f50,
         "baseline": f"p99 {f99:.1f} us; numba p50 {n50:.1f} us"},
    ]


def export_time() -> list[dict]:
    """`workbench export --controller nmpc … --target c` in process: the 10,000-step
    verification trial, generation, syntax check, compile, both replays; against the compile
    alone."""
    from workbench.export.run import ExportConfig, run_export
    from workbench.models.artifacts import save

    model = _model(5)
    with tempfile.TemporaryDirectory(dir=Path.cwd()) as tmp:
        folder = Path(tmp) / "m"
        save(model, folder, dataset={"id": "bench", "ranges": {}}, report={})
        cfg = ExportConfig(target="c", out=Path(tmp) / "nmpc", model=folder, controller="nmpc",
                           options={"rho": 50.0})
        cpu0, t0 = time.process_time(), time.perf_counter()
        manifest = run_export(cfg)
        wall, cpu = time.perf_counter() - t0, time.process_time() - cpu0
    compile_s = manifest["compile"]["seconds"]
    return [{"name": "export NMPC to C (verify 10k, compile)", "value": wall, "unit": "s",
             "budget": "<= 10 s", "ok": wall <= 10, "ratio": wall / compile_s,
             "baseline": f"compile alone {compile_s:.2f} s; CPU {cpu:.2f} s (this process, "
                         f"the compiler's not counted); max rel diff "
                         f"{manifest['verified']['max_rel_diff']:.2g}"}]


def replay_conditioning() -> list[dict]:
    """The numba NMPC replayed on the bench trial twice, the second time with y(100) + 1e-13
    µm: the largest relative difference of its commands over 10,000 steps (docs/export.md)."""
    model, plant, ctl, _ = _setup()
    t = np.arange(1, 10_000 + 64) / 1e4
    rest = plant.reset(3)
    reference = 4 * np.sin(2 * np.pi * 10 * t - np.pi / 2) + 4 + rest.displacement_um
    rec = V.trial_record(ctl, plant, reference, seed=3, steps=10_000, source={})
    base = V.python_commands(ctl, rec)
    y = rec.measurement.copy()
    y[100] += 1e-13
    moved = V.python_commands(ctl, V.Record(rec.reference, y, rec.command, rec.rest, {}))
    rel = float(np.max(np.abs(moved - base)) / np.max(np.abs(base)))
    return [{"name": "numba replay moved by 1e-13 um (rel)", "value": rel * 1e9, "unit": "e-9",
             "budget": "—", "ok": True, "ratio": rel / 1e-9,
             "baseline": "numba's commands against its own over 10,000 steps after y(100) + "
                         "1e-13 um; ratio to the verification's 1e-9 bound"}]


BENCHMARKS = [c_nmpc_step, export_time, replay_conditioning]
