"""What a recipe is, once read: its stages (`Stage`, `Recipe`), what each command accepts and
declares (`Verb`, `Io`), and the syntax they share (``${NAME}``, an option's text).

`workbench.pipeline.recipe` reads a TOML file into these; `workbench.pipeline.matrix` expands a
stage's matrix into cells; the runner, the cache and the verbs' declarations use them.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from workbench.errors import ConfigError

VAR = re.compile(r"\$\{([A-Za-z_][A-Za-z0-9_]*)\}")


class RecipeError(ConfigError):
    """A recipe refused before anything ran; the message names the file and line."""


ARGS = "<args>"  # in an `Io`, the command's positional arguments


@dataclass(frozen=True)
class Io:
    """What a command reads and writes, declared by the command beside its own arguments
    (`workbench.cli.verbs.VerbParser.declare`): the options (or `ARGS`) that name files or
    folders read, dataset versions ``NAME[@vN]`` read, files or folders written, whether its
    first positional argument names the dataset it writes, and the ``--set KEY=models/NAME``
    keys that read a model."""

    reads: tuple[str, ...] = ()
    datasets: tuple[str, ...] = ()
    writes: tuple[str, ...] = ()
    dataset_out: bool = False
    set_models: tuple[str, ...] = ()


@dataclass(frozen=True)
class Verb:
    """What the command line accepts for one command, as its parser recorded it: long options
    without the dashes, those that take no value, those that repeat, the options the runner
    owns that it takes (``workspace``, ``force``), and its `Io` (None: an inspection, never
    cached)."""

    name: str
    options: frozenset[str]
    flags: frozenset[str]
    repeatable: frozenset[str] = frozenset()
    runner_options: frozenset[str] = frozenset()
    io: Io | None = None


@dataclass(frozen=True)
class Stage:
    name: str
    verb: str
    args: tuple[str, ...]
    options: Mapping[str, Any]        # resolved: variables substituted, --set applied
    note: str = ""
    line: int = 0
    background: bool = False
    ready: str | None = None
    accept_exit: tuple[int, ...] = (0,)  # e.g. (0, 3): a trial that diverged is a result too
    expect: tuple[tuple[str, float, float], ...] = ()  # (dotted key of its --json, lo, hi)
    group: str = ""                   # a matrix cell: the [stage.NAME] it came from
    cell: Mapping[str, Any] = field(default_factory=dict)  # … and its matrix values

    @property
    def family(self) -> str:
        """The [stage.NAME] table this stage came from (itself, outside a matrix)."""
        return self.group or self.name

    def argv(self) -> list[str]:
        """The command line this stage runs, e.g. ``["train", "narmax", "--dataset", "d"]``."""
        out = [*self.verb.split(), *self.args]
        for key, value in self.options.items():
            if value is True:
                out.append(f"--{key}")
            elif value is False or value is None:
                continue
            elif isinstance(value, list):
                for item in value:
                    out += [f"--{key}", text(item)]
            else:
                out += [f"--{key}", text(value)]
        return out

    def writes(self, io: Io | None) -> list[str]:
        """What this stage writes, by its command's declaration: paths, and ``dataset:NAME``
        for a dataset version."""
        io = io or Io()
        out = [v for key in io.writes
               for v in (list(self.args) if key == ARGS else self.values(key))]
        if io.dataset_out and self.args:
            out.append(f"dataset:{self.args[0]}")
        return out

    def values(self, key: str) -> list[str]:
        value = self.options.get(key)
        if value is None or isinstance(value, bool):
            return []
        return [text(v) for v in value] if isinstance(value, list) else [text(value)]


@dataclass(frozen=True)
class Recipe:
    path: Path
    name: str
    description: str
    stages: tuple[Stage, ...]
    vars: Mapping[str, Any] = field(default_factory=dict)

    def stage(self, name: str) -> Stage:
        """The stage called ``name``, or the first cell of the matrix stage ``name``."""
        for s in self.stages:
            if s.name == name or s.group == name:
                return s
        names = dict.fromkeys(s.family for s in self.stages)
        raise RecipeError(f"{self.path}: no stage {name!r}; its stages are {', '.join(names)}")


def text(value: Any) -> str:
    """An option's value as the command line gets it: whole floats keep their ``.0``."""
    if isinstance(value, float) and value.is_integer():
        return repr(value)
    return str(value)
