"""Controllers side by side on the same references — `001_…` Table IV.

One `TrialRequest` per (reference, controller) on the same plant and seed; each is an
independent trial logged under the output folder, so the cells can run in any order or
anywhere. The table holds RMS / MAX (or other metrics) per row (reference) and column
(controller), with the ratio of the first controller's figure to each other's — on the
measured displacement (each reading against the reference at the instant it measured) and,
where the plant knows its truth (a simulator), on the true position beside it, each column
saying which.
"""

from __future__ import annotations

import math

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from workbench.composition.plants import PlantSpec
from workbench.composition.request import TrialRequest
from workbench.errors import ConfigError
from workbench.executor import ExecutorSpec, TasksFailed, map_calls
from workbench.trials import run_trial

METRICS = {"mae": "MAE", "rmse": "RMS", "max": "MAX", "iae": "IAE", "mean_iae": "mean IAE",
           "rrmse": "RRMSE %", "final_error": "final"}


@dataclass(frozen=True)
class CompareRequest:
    """``controllers`` on ``rows`` of (reference kind, frequency [Hz]); ``models`` and
    ``options`` per controller; the rest as a trial's."""

    plant: PlantSpec
    controllers: tuple[str, ...]
    rows: tuple[tuple[str, float], ...]
    out_dir: Path
    models: dict[str, Path | None] = field(default_factory=dict)
    options: dict[str, dict[str, Any]] = field(default_factory=dict)
    amplitude_um: float = 4.0
    offset_um: float = 4.0
    duration_s: float = 1.0
    settle_s: float = 0.2
    seed: int | None = None
    force: bool = False


def parse_references(items: list[str]) -> list[tuple[str, float]]:
    """``["sine:1,10,50"]`` -> [("sine", 1.0), ("sine", 10.0), ("sine", 50.0)]."""
    rows = []
    for item in items:
        kind, sep, freqs = item.partition(":")
        if not sep or not freqs:
            raise ConfigError(f"--references {item!r}: expected KIND:F1,F2,… e.g. sine:1,10,50")
        try:
            freqs_hz = [float(f) for f in freqs.split(",")]
        except ValueError:
            raise ConfigError(f"--references {item!r}: frequencies must be numbers, e.g. "
                              "sine:1,10,50") from None
        bad = [f for f in freqs_hz if not (math.isfinite(f) and f > 0)]
        if bad:
            raise ConfigError(f"--references {item!r}: {bad[0]:g} is not a positive frequency "
                              "in Hz")
        rows += [(kind, f) for f in freqs_hz]
    return rows


def cells(request: CompareRequest) -> list[tuple[int, str, TrialRequest]]:
    """(row index, controller, trial) for every cell of the table."""
    from workbench.references import ReferenceSpec

    out = []
    for i, (kind, f) in enumerate(request.rows):
        spec = ReferenceSpec.parse(kind, {"frequency_hz": f, "amplitude": request.amplitude_um,
                                          "offset": request.offset_um})
        for ctl in request.controllers:
            trial = TrialRequest(plant=request.plant, controller=ctl,
                                 out=request.out_dir / f"{ctl}_{kind}{f:g}.mcap",
                                 reference=spec, duration_s=request.duration_s,
                                 model=request.models.get(ctl),
                                 options=dict(request.options.get(ctl, {})),
                                 settle_s=request.settle_s, seed=request.seed,
                                 force=request.force)
            out.append((i, ctl, trial))
    return out


def _run_cell(task: tuple[TrialRequest, Callable[[str], Path]]):
    """One cell in a worker (module-level, so a process pool or Ray can ship it)."""
    trial, resolve = task
    return run_trial(trial, resolve=resolve)


def run_compare(request: CompareRequest, *, resolve: Callable[[str], Path] = Path,
                on_cell: Callable[[str, float, str, Any], None] | None = None,
                executor: ExecutorSpec | None = None) -> list[dict]:
    """Run every cell; returns one row per reference with each controller's metrics, status
    and log. ``on_cell(kind, frequency, controller, summary)`` sees each as it finishes.

    ``executor`` (default: one after another, here) runs the cells side by side: each is an
    independent trial with its own seed and log, so the table is the serial one, bit for
    bit. A cell that fails fails alone: the others complete, then `TasksFailed` names it.
    """
    if not request.controllers:
        raise ConfigError("--controllers names no controller")
    results = [{"reference": kind, "frequency_hz": f,
                "controllers": dict.fromkeys(request.controllers)}  # table order, not finish order
               for kind, f in request.rows]
    todo = cells(request)
    try:
        for n, s in map_calls(_run_cell, [(trial, resolve) for _, _, trial in todo],
                              executor or ExecutorSpec()):
            i, ctl, trial = todo[n]
            results[i]["controllers"][ctl] = {
                **{k: s.metrics[k] for k in METRICS}, "status": s.status, "log": str(trial.out),
                "true": {k: s.metrics_true[k] for k in METRICS} if s.metrics_true else None,
                "reading_latency_s": (s.reading_latency or {}).get("s")}
            if on_cell is not None:
                on_cell(*request.rows[i], ctl, s)
    except TasksFailed as exc:
        named = "; ".join(f"{todo[n][1]} on {request.rows[todo[n][0]][0]} "
                          f"{request.rows[todo[n][0]][1]:g} Hz: {e}" for n, e in exc.failures)
        raise TasksFailed(f"{len(exc.failures)} of {len(todo)} cells failed ({named}); the "
                          "others completed and their logs are written", exc.failures) from None
    return results


def markdown(results: list[dict], controllers: list[str],
             metrics: list[str] = ("rmse", "max")) -> str:
    """The table: one row per reference, each controller's ``metrics`` on the measured
    displacement (the first one gives the ratios of the baseline, the first controller, to
    each other), then — where every cell knows the truth — the same on the true position."""
    truth = all(r["controllers"][c].get("true") for r in results for c in controllers)
    parts = [("measured", lambda r: r)] + ([("true", lambda r: r["true"])] if truth else [])
    base, first = controllers[0], metrics[0]
    names = " / ".join(METRICS[m] for m in metrics)
    head, rule = "| reference", "|---"
    for label, _ in parts:
        head += "".join(f" | {c} {names} (um, {label})" for c in controllers)
        head += "".join(f" | {base}/{c} ({label})" for c in controllers[1:])
        rule += "|---" * (2 * len(controllers) - 1)
    lines = [head + " |", rule + "|"]
    for row in results:
        cells_ = [f"{row['reference']} {row['frequency_hz']:g} Hz"]
        for _, pick in parts:
            for c in controllers:
                r = row["controllers"][c]
                mark = "" if r["status"] == "completed" else f" ({r['status']})"
                cells_.append(" / ".join(f"{pick(r)[m]:.4g}" for m in metrics) + mark)
            for c in controllers[1:]:
                b, r = pick(row["controllers"][base])[first], pick(row["controllers"][c])[first]
                cells_.append(f"{b / r:.1f}×" if r > 0 else "—")
        lines.append("| " + " | ".join(cells_) + " |")
    note = ("\nMeasured: each reading against the reference at the instant it measured the "
            "stage (its latency); true: the simulator's stage position at t against r(t).\n"
            if truth else "\nMeasured: each reading against the reference at the instant it "
            "measured the stage (its latency); this plant reports no true position.\n")
    return "\n".join(lines) + "\n" + note
