"""``workbench run``: run a pipeline recipe, reusing the stages whose inputs are unchanged.

A recipe (``pipelines/*.toml``) lists stages; each is one `workbench` command written as a
TOML table whose keys are the command's long options. A stage whose command line and input
content hashes match an earlier successful run is not re-run: its outputs are reused and the
run says so. A failed stage stops the run, naming it; what finished stays reusable. Each run
writes runs/<pipeline>/<id>/run.json, report.md and every stage's console output.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from workbench.cli.common import add_executor_options, executor_spec, workspace

def add(sub, parents) -> None:
    p = sub.add_parser("run", help="run a pipeline recipe (pipelines/*.toml) with cached stages",
                       description=__doc__, parents=parents,
                       formatter_class=argparse.RawDescriptionHelpFormatter,
                       epilog="examples:\n"
                              "  workbench run pipelines/quickstart.toml\n"
                              "  workbench run pipelines/quickstart.toml --set duration=5\n"
                              "  workbench run pipelines/quickstart.toml --set train.max-iter=50 "
                              "--from train\n"
                              "  workbench run pipelines/quickstart.toml --dry-run\n"
                              "Recipe format: docs/pipelines.md")
    p.add_argument("recipe", type=Path, metavar="RECIPE.toml")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a [vars] variable (NAME=VALUE) or one stage's option "
                        "(STAGE.OPTION=VALUE); repeatable")
    p.add_argument("--from", dest="start", metavar="STAGE",
                   help="re-run this stage and every later one; earlier ones are not run")
    p.add_argument("--only", metavar="STAGE", help="re-run this one stage only")
    p.add_argument("--force", action="store_true", help="re-run every stage, cached or not")
    add_executor_options(p, "stages at once: a matrix's cells and stages whose inputs are "
                            "ready")
    p.add_argument("--dry-run", action="store_true",
                   help="check the recipe and print the commands, without running them")
    p.set_defaults(run=run)


def run(args) -> int:
    from workbench.cli.verbs import verbs
    from workbench.errors import ConfigError
    from workbench.pipeline.recipe import load
    from workbench.pipeline.runner import Runner

    parser = args.parser
    overrides = {}
    for item in args.set:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"--set {item!r}: expected KEY=VALUE, e.g. --set duration=5")
        overrides[key.strip()] = value
    spec = executor_spec(args)
    ws = workspace(args)
    table = verbs(parser)
    recipe = load(args.recipe, table, overrides, builtins={"workspace": str(ws.root)})
    runner = Runner(recipe, ws, execute=args.execute, verbs=table)
    if args.dry_run:
        stages = runner.select(start=args.start, only=args.only)
        runner.check(stages)
        for stage in stages:
            print(f"{stage.name}: workbench {' '.join(stage.argv())}")
        return 0
    runner.run(start=args.start, only=args.only, force=args.force, executor=spec)
    return 0
