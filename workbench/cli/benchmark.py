"""``workbench benchmark``: regenerate a public identification benchmark's records from its
published equations and signals, as files ``workbench import`` takes."""

from __future__ import annotations

import argparse
from pathlib import Path

from workbench.cli.common import print_json, seed, workspace

EPILOG = """benchmarks:
  boucwen  Bouc-Wen hysteretic benchmark (Noël & Schoukens 2016): a 5-150 Hz random-phase
           multisine training record (5 periods of 8192 samples at 750 Hz, with the benchmark's
           output noise), a multisine test and a 5-150 Hz sine-sweep test (docs/models.md)

example:
  workbench benchmark boucwen --out bw
  workbench import bw/train.csv --out runs/train.mcap --time t_s --command force_n \\
      --displacement displacement_um"""


def add(sub, parents) -> None:
    p = sub.add_parser("benchmark", help="regenerate a public identification benchmark's records",
                       description=__doc__, epilog=EPILOG, parents=parents,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("name", choices=["boucwen"], help="the benchmark to regenerate")
    p.add_argument("--out", type=Path, required=True, metavar="DIR",
                   help="the folder to write")
    p.add_argument("--seed", type=seed, default=0, help="multisine phases and noise (default 0)")
    p.add_argument("--format", choices=["csv", "parquet"], default="csv",
                   help="file format (default: %(default)s)")
    p.add_argument("--noisy-tests", action="store_true",
                   help="add the benchmark's output noise to the test records too")
    p.add_argument("--force", action="store_true", help="replace existing files in --out")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(run=run)


def run(args) -> int:
    from workbench import boucwen

    out = workspace(args).output(args.out)
    boucwen.targets(out, fmt=args.format, force=args.force)  # refuse before minutes of work
    records = boucwen.generate(args.seed, noisy_tests=args.noisy_tests)
    paths = boucwen.write(records, out, fmt=args.format, force=args.force)
    summary = {"benchmark": "boucwen", "seed": args.seed, "files": [str(p) for p in paths],
               "samples": {name: int(getattr(records, name)[0].size) for name in boucwen.FILES},
               "rate_hz": boucwen.FS_HZ}
    if args.json:
        print_json(summary)
        return 0
    for path, name in zip(paths, boucwen.FILES):
        print(f"wrote {path}: {summary['samples'][name]} samples at 750 Hz "
              "(t_s, force_n, displacement_um)")
    return 0
