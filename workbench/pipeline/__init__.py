"""Declarative pipelines: ``pipelines/*.toml`` recipes of `workbench` commands, with cached stages.

`recipe.load` parses and checks a recipe against the commands' own options (as each command's
parser records them, `workbench.cli.verbs`); `runner.Runner` runs its stages, reusing those whose
command line and input hashes are unchanged; every run leaves ``run.json`` and ``report.md``
under ``runs/<pipeline>/<id>/``. The commands themselves are passed in (an ``execute(argv)``
callable), so this package sits below the CLI it drives. Import the submodules directly: this
package imports nothing, so a command that only reads a recipe's options stays light.
"""
