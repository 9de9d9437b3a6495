"""``workbench compare``: controllers side by side on the same references — `001_…` Table IV.

Runs one trial per (reference, controller) on the same plant and seed, logs each under
``--out-dir``, and prints RMS / MAX per row (reference) and column (controller), with the
ratio of the first controller's RMS to each other's. ``--markdown FILE`` writes the same table
for a report.
"""

from __future__ import annotations

import math
import secrets
from pathlib import Path

from workbench.cli.common import (add_plant_options, finite_float, positive_float, print_json,
                                  seed, settle_seconds, workspace)
from workbench.cli.trial import model_paths
from workbench.config import parse_assignments
from workbench.errors import ConfigError


def add(sub, parents) -> None:
    p = sub.add_parser("compare", help="controllers side by side on the same references",
                       description=__doc__, parents=parents)
    add_plant_options(p)
    p.add_argument("--controllers", required=True, metavar="A,B,…",
                   help="e.g. pid,nmpc,dlmpc (the first is the baseline of the ratios)")
    p.add_argument("--model", type=Path, metavar="models/NAME")
    p.add_argument("--references", action="append", required=True, metavar="KIND:F1,F2,…",
                   help="e.g. sine:1,5,10,20,50,100 (repeatable)")
    p.add_argument("--amplitude", type=finite_float, default=4.0, metavar="UM")
    p.add_argument("--offset", type=finite_float, default=4.0, metavar="UM")
    p.add_argument("--duration", type=positive_float, default=1.0, metavar="S")
    p.add_argument("--settle", type=settle_seconds, default=0.2, metavar="S")
    p.add_argument("--seed", type=seed, metavar="N")
    p.add_argument("--set", action="append", default=[], metavar="CONTROLLER.KEY=VALUE",
                   help="an option for one controller, e.g. nmpc.rho=0.1, or a model of its "
                        "own: nmpc-multistep.model=models/ms (default: --model)")
    p.add_argument("--out-dir", type=Path, default=Path("runs/compare"), metavar="DIR")
    p.add_argument("--markdown", type=Path, metavar="FILE.md")
    p.add_argument("--metrics", default="rmse,max", metavar="A,B,…",
                   help="columns per controller: mae, rmse, max, iae, mean_iae, rrmse, "
                        "final_error (default: %(default)s; the first gives the ratios)")
    p.add_argument("--force", action="store_true", help="replace existing trial logs")
    p.add_argument("--json", action="store_true")
    p.set_defaults(run=run)


def parse_references(items: list[str]) -> list[tuple[str, float]]:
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


def run(args) -> int:
    from workbench.references import ReferenceSpec
    from workbench.trials import run_controlled_trial

    ws = workspace(args)
    controllers = [c.strip() for c in args.controllers.split(",") if c.strip()]
    if not controllers or len(set(controllers)) < len(controllers):
        raise ConfigError(f"--controllers {args.controllers!r}: name each controller once, "
                          "e.g. pid,nmpc")
    options: dict[str, dict] = {c: {} for c in controllers}
    for key, value in parse_assignments(args.set, option="--set").items():
        ctl, dot, name = key.partition(".")
        if not dot or ctl not in options:
            raise ConfigError(f"--set {key}=…: prefix the option with one of the controllers, "
                              f"e.g. {controllers[0]}.{key}")
        options[ctl][name] = value
    models = {c: options[c].pop("model", args.model) for c in controllers}  # CTL.model=…
    options = {c: model_paths(o, ws) for c, o in options.items()}
    rows = parse_references(args.references)
    metrics = [m.strip() for m in args.metrics.split(",") if m.strip()]
    unknown = [m for m in metrics if m not in METRICS]
    if unknown or not metrics:
        raise ConfigError(f"--metrics {args.metrics!r}: choose from {', '.join(METRICS)}")
    trial_seed = args.seed if args.seed is not None else secrets.randbelow(2**31)
    out_dir = ws.output(args.out_dir)
    results = []
    for kind, f in rows:
        spec = ReferenceSpec.parse(kind, {"frequency_hz": f, "amplitude_v": args.amplitude,
                                          "offset_v": args.offset})
        row = {"reference": kind, "frequency_hz": f, "controllers": {}}
        for ctl in controllers:
            out = out_dir / f"{ctl}_{kind}{f:g}.mcap"
            s = run_controlled_trial(
                plant=args.plant, plant_args=parse_assignments(args.plant_arg,
                                                              option="--plant-arg"),
                rate_hz=args.rate, controller=ctl,
                model=ws.input(models[ctl]) if models[ctl] else None, options=options[ctl],
                reference=spec, duration_s=args.duration, settle_s=args.settle,
                seed=trial_seed, out=out, force=args.force)
            row["controllers"][ctl] = {**{k: s.metrics[k] for k in METRICS},
                                       "status": s.status, "log": str(out)}
            print(f"  {kind} {f:g} Hz  {ctl:<8} RMS {s.metrics['rmse']:.4g} um  "
                  f"[{s.status}]", flush=True)
        results.append(row)
    table = markdown(results, controllers, metrics)
    if args.markdown:
        path = ws.output(args.markdown)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(table)
    if args.json:
        print_json({"plant": args.plant, "seed": trial_seed, "rows": results})
    else:
        print(table)
    return 0


METRICS = {"mae": "MAE", "rmse": "RMS", "max": "MAX", "iae": "IAE", "mean_iae": "mean IAE",
           "rrmse": "RRMSE %", "final_error": "final"}


def markdown(results: list[dict], controllers: list[str],
             metrics: list[str] = ("rmse", "max")) -> str:
    """The table: one row per reference, each controller's ``metrics`` (the first one gives
    the ratios of the baseline, the first controller, to each other)."""
    base, first = controllers[0], metrics[0]
    names = " / ".join(METRICS[m] for m in metrics)
    head = "| reference | " + " | ".join(f"{c} {names} (um)" for c in controllers)
    head += "".join(f" | {base}/{c}" for c in controllers[1:]) + " |\n"
    head += "|---" * (1 + len(controllers) + len(controllers) - 1) + "|\n"
    lines = []
    for row in results:
        cells = [f"{row['reference']} {row['frequency_hz']:g} Hz"]
        for c in controllers:
            r = row["controllers"][c]
            mark = "" if r["status"] == "completed" else f" ({r['status']})"
            cells.append(" / ".join(f"{r[m]:.4g}" for m in metrics) + mark)
        for c in controllers[1:]:
            b, r = row["controllers"][base][first], row["controllers"][c][first]
            cells.append(f"{b / r:.1f}×" if r > 0 else "—")
        lines.append("| " + " | ".join(cells) + " |")
    return head + "\n".join(lines) + "\n"
