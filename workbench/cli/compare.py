"""``workbench compare``: controllers side by side on the same references — `001_…` Table IV.

Runs one trial per (reference, controller) on the same plant and seed, logs each under
``--out-dir``, and prints RMS / MAX per row (reference) and column (controller), with the
ratio of the first controller's RMS to each other's. ``--markdown FILE`` writes the same table
for a report.
"""

from __future__ import annotations

import secrets
import sys
from pathlib import Path

from workbench.cli.common import (add_executor_options, add_plant_options, executor_spec,
                                  finite_float, plant_spec, positive_float, print_json, seed,
                                  settle_seconds, workspace)
from workbench.cli.trial import model_paths
from workbench.config import parse_assignments
from workbench.control.base import MODEL_OPTIONS
from workbench.errors import ConfigError


def add(sub, parents) -> None:
    p = sub.add_parser("compare", help="controllers side by side on the same references",
                       description=__doc__, parents=parents)
    add_plant_options(p)
    p.add_argument("--controllers", required=True, metavar="A,B,…",
                   help="e.g. pid,nmpc,dlmpc (the first is the baseline of the ratios)")
    p.add_argument("--model", type=Path, metavar="models/NAME",
                   help="the model every model-based controller predicts with")
    p.add_argument("--references", action="append", required=True, metavar="KIND:F1,F2,…",
                   help="e.g. sine:1,5,10,20,50,100 (repeatable)")
    p.add_argument("--amplitude", type=finite_float, default=4.0, metavar="UM",
                   help="every reference's peak deviation, um (default: %(default)s)")
    p.add_argument("--offset", type=finite_float, default=4.0, metavar="UM",
                   help="every reference's centre, um (default: %(default)s)")
    p.add_argument("--duration", type=positive_float, default=1.0, metavar="S",
                   help="seconds of tracking per trial (default: %(default)s)")
    p.add_argument("--settle", type=settle_seconds, default=0.2, metavar="S",
                   help="settling before each tracking phase, s (default: %(default)s)")
    p.add_argument("--seed", type=seed, metavar="N",
                   help="the simulator's noise seed, the same for every trial (random and "
                        "recorded when omitted)")
    p.add_argument("--set", action="append", default=[], metavar="CONTROLLER.KEY=VALUE",
                   help="an option for one controller, e.g. nmpc.rho=0.1, or a model of its "
                        "own: nmpc-multistep.model=models/ms (default: --model)")
    p.add_argument("--out-dir", type=Path, default=Path("runs/compare"), metavar="DIR",
                   help="where the trial logs go (default: %(default)s)")
    p.add_argument("--markdown", type=Path, metavar="FILE.md",
                   help="also write the table as Markdown")
    p.add_argument("--metrics", default="rmse,max", metavar="A,B,…",
                   help="columns per controller: mae, rmse, max, iae, mean_iae, rrmse, "
                        "final_error (default: %(default)s; the first gives the ratios)")
    p.add_argument("--force", action="store_true", help="replace existing trial logs")
    p.add_argument("--json", action="store_true", help="print the table as JSON")
    add_executor_options(p, "cells at once, each an independent trial")
    p.declare(reads=("model",), writes=("out-dir", "markdown"), 
              set_models=("model", *MODEL_OPTIONS))
    p.set_defaults(run=run)


def run(args) -> int:
    from workbench.comparing import METRICS, CompareRequest, markdown, parse_references, \
        run_compare

    spec = executor_spec(args)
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
    metrics = [m.strip() for m in args.metrics.split(",") if m.strip()]
    unknown = [m for m in metrics if m not in METRICS]
    if unknown or not metrics:
        raise ConfigError(f"--metrics {args.metrics!r}: choose from {', '.join(METRICS)}")
    request = CompareRequest(
        plant=plant_spec(args), controllers=tuple(controllers),
        rows=tuple(parse_references(args.references)), out_dir=ws.output(args.out_dir),
        models={c: ws.input(m) if m else None for c, m in models.items()},
        options={c: model_paths(o, ws) for c, o in options.items()},
        amplitude_um=args.amplitude, offset_um=args.offset, duration_s=args.duration,
        settle_s=args.settle, force=args.force,
        seed=args.seed if args.seed is not None else secrets.randbelow(2**31))

    def printed(kind, f, ctl, s):  # progress; with --json, stdout holds the JSON alone
        true = f", true {s.metrics_true['rmse']:.4g} um" if s.metrics_true else ""
        print(f"  {kind} {f:g} Hz  {ctl:<8} RMS {s.metrics['rmse']:.4g} um measured{true}  "
              f"[{s.status}]", flush=True, file=sys.stderr if args.json else sys.stdout)

    results = run_compare(request, resolve=ws.input, on_cell=printed, executor=spec)
    table = markdown(results, controllers, metrics)
    if args.markdown:
        path = ws.output(args.markdown)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(table)
    if args.json:
        print_json({"plant": args.plant, "seed": request.seed, "rows": results})
    else:
        print(table)
    return 0
