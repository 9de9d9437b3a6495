"""``workbench`` command line: parse, build a config, call one stage, print. No logic here.

Each verb lives in a small module with ``add(subparsers)`` registering its parser and a
``run(args) -> int`` function; this table is the whole routing.
"""

from __future__ import annotations

import argparse
import signal
import sys
import warnings

from workbench import __version__
from workbench.cli import (acquire, benchmark, compare, datasets, evaluate, export, imports,
                           logs, metrics, plants, replay, rig, run, train, trial, view)
from workbench.cli.common import workspace_parent
from workbench.cli.verbs import VerbParser
from workbench.errors import WorkbenchError

VERBS = (acquire, imports, datasets, train, evaluate, trial, replay, compare, metrics, view, logs,
         plants, rig, run, export, benchmark)


def build_parser() -> VerbParser:
    parser = VerbParser(
        prog="workbench",
        description="Identify and control piezoelectric actuators: excite a rig or simulator, "
                    "log to MCAP, version datasets, train models, run controllers.",
        epilog="Run `workbench VERB --help` for a verb's options. Docs: docs/plants.md, "
               "log-format.md, datasets.md, models.md, control.md, viz.md, rigs.md, "
               "pipelines.md.")
    parser.add_argument("--version", action="version", version=f"workbench {__version__}")
    sub = parser.add_subparsers(dest="verb", metavar="VERB", required=True)
    parents = [workspace_parent()]
    for verb in VERBS:
        verb.add(sub, parents)
    return parser


def _terminate(signum, frame):  # SIGTERM finishes logs like Ctrl-C does
    raise KeyboardInterrupt


def _warn(message, category, filename, lineno, file=None, line=None):
    print(f"warning: {message}", file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    args.parser, args.execute = parser, main  # `run` drives the other verbs through these
    signal.signal(signal.SIGTERM, _terminate)
    warnings.showwarning = _warn
    try:
        return args.run(args)
    except WorkbenchError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted: outputs were closed cleanly", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0
