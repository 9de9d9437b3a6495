"""``workbench export``: a model or a controller out of Python — C99 for a real-time target,
ONNX, or the weights as .npz / .mat — verified against the Python runtime before anything is
written (docs/export.md).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from workbench.cli.common import add_plant_options, print_json, workspace
from workbench.config import parse_assignments

EPILOG = """examples:
  workbench export models/narmax --target c --out export/narmax      # the model's recursion
  workbench export --controller nmpc --model models/narmax --target c --out export/nmpc
  workbench export --controller pid --set kp=26 --set ki=3e5 --target c --out export/pid
  workbench export models/gru --target onnx --out export/gru.onnx
  workbench export models/narmax --target mat --out export/narmax.mat

C: one header and source per unit, no allocation, libm only; compiled with the system C
compiler and replayed against the Python runtime on 10,000 steps of a trial (or --log) before
the folder is written; --no-compile writes the sources alone, unverified."""


def add(sub, parents) -> None:
    p = sub.add_parser("export", help="export a model or controller to C, ONNX, .npz or .mat",
                       description=__doc__, epilog=EPILOG, parents=parents,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("source", nargs="?", type=Path, metavar="models/NAME",
                   help="the model to export (or give --controller)")
    p.add_argument("--target", required=True, metavar="TARGET", help="c, onnx, npz or mat")
    p.add_argument("--out", required=True, type=Path, metavar="PATH",
                   help="a folder for c, a file for onnx, npz and mat")
    p.add_argument("--controller", metavar="NAME", help="export a controller: nmpc, dlmpc, pid")
    p.add_argument("--model", type=Path, metavar="models/NAME",
                   help="the model the controller predicts with (nmpc, dlmpc)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="controller option, as for workbench trial (repeatable)")
    add_plant_options(p)
    p.add_argument("--float", action="store_true",
                   help="single precision (C and ONNX; default double)")
    p.add_argument("--no-compile", action="store_true",
                   help="write the C sources alone: no compiler needed, not verified")
    p.add_argument("--log", type=Path, metavar="FILE.mcap",
                   help="verify on this logged trial (default: a trial run now on the plant)")
    p.add_argument("--steps", type=int, default=10_000, metavar="N",
                   help="verification steps (default: %(default)s)")
    p.add_argument("--force", action="store_true", help="replace an existing --out")
    p.add_argument("--json", action="store_true", help="print the manifest as JSON")
    p.set_defaults(run=run)


def run(args) -> int:
    from workbench.cli.trial import model_paths
    from workbench.errors import ConfigError
    from workbench.export.run import ExportConfig, run_export
    from workbench.export.verify import VerificationFailed

    ws = workspace(args)
    if args.source is not None and args.model is not None and args.source != args.model:
        raise ConfigError(f"two models given ({args.source} and --model {args.model}); give one")
    model = args.source if args.source is not None else args.model
    cfg = ExportConfig(
        target=args.target, out=ws.output(args.out),
        model=ws.input(model) if model is not None else None, controller=args.controller,
        precision="float" if args.float else "double", compile=not args.no_compile,
        log=ws.input(args.log) if args.log else None, steps=args.steps, force=args.force,
        plant=args.plant, plant_args=parse_assignments(args.plant_arg, option="--plant-arg"),
        rate_hz=args.rate, options=model_paths(parse_assignments(args.set, option="--set"), ws))
    try:
        manifest = run_export(cfg)
    except VerificationFailed as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    report(manifest, args.out, args.json)
    return 0


def report(m: dict, out: Path, as_json: bool) -> None:
    if as_json:
        print_json(m)
        return
    print(f"export {m['target']} -> {out}  ({m['title']})")
    v = m.get("verified")
    if v:
        on = v.get("bound_on", "max_rel_diff")
        print(f"  verified      {v['steps']} steps against the Python runtime: max relative "
              f"difference {v['max_rel_diff']:.3g}, max absolute {v['max_abs_diff']:.3g} "
              f"({on.replace('_', ' ')} bound {v['bound']:g})")
    elif m.get("target") == "c":
        print("  verified      no (--no-compile: the sources alone)")
    if m.get("compile", {}).get("seconds"):
        print(f"  compiled      {m['compile']['compiler']} in {m['compile']['seconds']:.2f} s")
    if m.get("seconds") is not None:
        print(f"  took          {m['seconds']:.2f} s")
