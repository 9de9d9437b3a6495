"""``workbench import``: turn a record from another system (CSV, Parquet, MATLAB .mat) into a
session log, so it enters datasets like any acquisition."""

from __future__ import annotations

import argparse
from pathlib import Path

from workbench.cli.common import positive_float, print_json, workspace
from workbench.config import parse_assignments
from workbench.pipeline.recipe_model import ARGS

EPILOG = """examples:
  workbench import data.csv --out runs/ext.mcap --time t_s --command force_n \\
      --displacement displacement_um
  workbench import scope.parquet --out runs/scope.mcap --rate 20000 --command u --displacement y \\
      --unit u=V --unit y=um
  workbench import run.mat --out runs/sim.mcap --time ans.time --command 'ans.signals.values[0]' \\
      --displacement 'ans.signals.values[1]'
  workbench import uval_multisine.mat --with yval_multisine.mat --rate 750 --out runs/bw.mcap \\
      --command uval_multisine --displacement yval_multisine --unit uval_multisine=N \\
      --unit yval_multisine=m          # the Bouc-Wen benchmark's own files, one signal each

Units come from --unit COL=UNIT, else from a suffix of the column name (_v, _n, _um, _mm, _nm,
_m, …). MATLAB structures are addressed with dots and [i] (Simulink 'Structure with time',
dSPACE exports)."""


def add(sub, parents) -> None:
    p = sub.add_parser("import", help="convert a CSV/Parquet/.mat record into a session log",
                       description=__doc__, epilog=EPILOG, parents=parents,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("source", type=Path, metavar="FILE", help=".csv/.tsv/.txt, .parquet or .mat")
    p.add_argument("--out", type=Path, required=True, metavar="FILE.mcap",
                   help="the session log to write")
    p.add_argument("--command", required=True, metavar="COL", help="the input column")
    p.add_argument("--displacement", required=True, metavar="COL", help="the output column")
    p.add_argument("--reference", metavar="COL", help="a reference column, if the record has one")
    p.add_argument("--end-effector", metavar="COL", help="a stick–slip end-effector column")
    timing = p.add_mutually_exclusive_group(required=True)
    timing.add_argument("--time", metavar="COL", help="the time column")
    timing.add_argument("--rate", type=positive_float, metavar="HZ",
                        help="sample rate, when there is no time column")
    p.add_argument("--time-unit", default="s", choices=["s", "ms", "us", "ns"],
                   help="unit of --time (default: %(default)s)")
    p.add_argument("--unit", action="append", default=[], metavar="COL=UNIT",
                   help="unit of a column (repeatable)")
    p.add_argument("--with", dest="also", action="append", type=Path, default=[], metavar="FILE",
                   help="another file whose columns join FILE's, row for row (repeatable): "
                        "records stored one signal per file")
    p.add_argument("--force", action="store_true", help="replace an existing --out")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.declare(reads=(ARGS,), writes=("out",))
    p.set_defaults(run=run)


def run(args) -> int:
    from workbench.importing import ImportConfig, import_record

    ws = workspace(args)
    columns = {"command": args.command, "displacement": args.displacement}
    if args.reference:
        columns["reference"] = args.reference
    if args.end_effector:
        columns["end_effector"] = args.end_effector
    units = parse_assignments(args.unit, option="--unit", raw=True)
    summary = import_record(ImportConfig(
        source=ws.input(args.source), out=ws.output(args.out), columns=columns, time=args.time,
        time_unit=args.time_unit, rate_hz=args.rate, units=units, force=args.force,
        also=tuple(ws.input(p) for p in args.also)))
    if args.json:
        print_json(summary)
        return 0
    units = ", ".join(f"{k} [{v or '?'}]" for k, v in summary["units"].items() if k != "t_ns")
    print(f"imported {args.source} -> {summary['out']}")
    print(f"  {summary['samples']} samples, {summary['duration_s']:.3f} s at "
          f"{summary['rate_hz']:.6g} Hz: {units}")
    print(f"  source SHA-256 {summary['sha256'][:16]}… recorded in the log")
    return 0
