"""``workbench`` command line: parse, build a config, call one stage, print. No logic here.

Each verb lives in a small module with ``add(subparsers)`` registering its parser and a
``run(args) -> int`` function; this table is the whole routing. Exit codes (docs/security.md):
0 ok, 1 runtime failure, 2 usage or validation error, 3 a trial that diverged or failed,
130 interrupted. Nothing prints a traceback unless ``--debug`` or ``WORKBENCH_DEBUG=1`` asks.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import warnings

from workbench import __version__
from workbench.cli import (acquire, benchmark, compare, datasets, evaluate, export, imports,
                           logs, metrics, plants, replay, rig, run, train, trial, view)
from workbench.cli.common import workspace_parent
from workbench.cli.failure import describe_unexpected
from workbench.cli.verbs import VerbParser
from workbench.errors import EXIT_INTERRUPTED, EXIT_USAGE, WorkbenchError

VERBS = (acquire, imports, datasets, train, evaluate, trial, replay, compare, metrics, view, logs,
         plants, rig, run, export, benchmark)
DEBUG_ENV = "WORKBENCH_DEBUG"

EPILOG = """Run `workbench VERB --help` for a verb's options. Docs: docs/plants.md, log-format.md,
datasets.md, models.md, control.md, viz.md, rigs.md, pipelines.md, export.md, security.md.

exit codes:
  0    success
  1    a runtime failure (a device that vanished, a file that cannot be written, a failed
       build, a bug)
  2    a usage or validation error (a bad option, value or input file)
  3    a trial that diverged or failed (its log is complete and says why)
  130  interrupted by Ctrl-C or SIGTERM (outputs closed cleanly)
Errors are one line; --debug (or WORKBENCH_DEBUG=1) adds the traceback of an unexpected one."""


def build_parser() -> VerbParser:
    parser = VerbParser(
        prog="workbench",
        description="Identify and control piezoelectric actuators: excite a rig or simulator, "
                    "log to MCAP, version datasets, train models, run controllers.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"workbench {__version__}")
    parser.add_argument("--debug", action="store_true",
                        help=f"print the traceback of an unexpected error (also {DEBUG_ENV}=1)")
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
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help/--version (0), or argparse's usage error (2)
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else EXIT_USAGE)
    args.parser, args.execute = parser, main  # `run` drives the other verbs through these
    signal.signal(signal.SIGTERM, _terminate)
    warnings.showwarning = _warn
    debug = args.debug or os.environ.get(DEBUG_ENV, "") not in ("", "0")
    try:
        return args.run(args)
    except WorkbenchError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("interrupted: outputs were closed cleanly", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:  # `workbench … | head`: the reader has what it wanted
        return 0
    except Exception as exc:  # noqa: BLE001 — never a traceback for a user, one line instead
        if debug:
            raise
        message, code = describe_unexpected(exc, DEBUG_ENV)
        print(f"error: {message}", file=sys.stderr)
        return code
