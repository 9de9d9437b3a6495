"""``workbench replay``: re-run a logged trial's reference through another controller.

Against a simulator (the logged plant by default, with the logged seed) or against an
identified model as digital twin (``--plant model:models/NAME``). The replay is itself a trial
log; ``workbench metrics`` compares it with the original.
"""

from __future__ import annotations

from pathlib import Path

from workbench.cli.common import Progress, print_json, workspace
from workbench.cli.trial import add_controller_options, controller_options, report
from workbench.config import parse_assignments
from workbench.control.base import MODEL_OPTIONS
from workbench.pipeline.recipe_model import ARGS


def add(sub, parents) -> None:
    p = sub.add_parser("replay", help="re-run a trial log's reference through a controller",
                       description=__doc__, parents=parents)
    p.add_argument("log", type=Path, metavar="TRIAL.mcap", help="the trial log to replay")
    add_controller_options(p)
    p.add_argument("--plant", metavar="SPEC", help="a preset, py:MODULE:CLASS or "
                   "model:models/NAME (default: the logged plant)")
    p.add_argument("--plant-arg", action="append", default=[], metavar="KEY=VALUE",
                   help="override a --plant parameter (repeatable; default: the logged ones)")
    p.add_argument("--out", type=Path, required=True, metavar="FILE.mcap",
                   help="the replay's trial log")
    p.add_argument("--force", action="store_true", help="replace an existing --out")
    p.add_argument("--json", action="store_true", help="print the summary and metrics as JSON")
    p.declare(reads=(ARGS, "model", "plant"), writes=("out",), set_models=MODEL_OPTIONS)
    p.set_defaults(run=run)


def run(args) -> int:
    from workbench.replaying import run_replay

    ws = workspace(args)
    bar = Progress(f"replay {args.controller}")
    try:
        summary = run_replay(
            ws.input(args.log), controller=args.controller, out=ws.output(args.out),
            plant=args.plant,
            plant_args=parse_assignments(args.plant_arg, option="--plant-arg") or None,
            model=ws.input(args.model) if args.model else None,
            options=controller_options(args, ws), force=args.force, resolve=ws.input,
            on_progress=bar)
    finally:
        bar.close()
    if args.json:
        print_json({**summary.as_dict(), **summary.metrics})
    else:
        report(summary, False)
    return 0 if summary.status == "completed" else 3
