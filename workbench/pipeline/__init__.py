"""Declarative pipelines: ``pipelines/*.toml`` recipes of `workbench` commands, with cached stages.

`recipe.load` parses and checks a recipe against the commands' own options; `Runner` runs its
stages, reusing those whose command line and input hashes are unchanged; every run leaves
``run.json`` and ``report.md`` under ``runs/<pipeline>/<id>/``. The commands themselves are
passed in (an ``execute(argv)`` callable), so this package sits below the CLI it drives.
"""

from workbench.pipeline.recipe import Recipe, RecipeError, Stage, Verb, load
from workbench.pipeline.runner import Runner, StageFailed, StageResult

__all__ = ["Recipe", "RecipeError", "Runner", "Stage", "StageFailed", "StageResult", "Verb",
           "load"]
