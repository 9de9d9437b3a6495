"""A pipeline recipe: a TOML file listing stages, each one `workbench` command written as a table.

    [pipeline]
    name = "quickstart"

    [vars]                      # `--set NAME=VALUE` overrides one; stages use "${NAME}"
    duration = 10

    [stage.acquire]             # stages run in file order; the table's name is the stage's
    verb = "acquire"            # the command: acquire, datasets create, train, trial, …
    args = []                   # positional arguments
    duration = "${duration}"    # every other key is the command's long option: --duration 10
    out = "runs/multisine.mcap"
    note = "…"                  # Markdown put beside the stage's output in report.md
    accept-exit = [0, 3]        # exit codes that count as done (3: a trial that diverged)
    json = true                 # its figures as JSON, so that it can carry the bands they
    expect = { rmse = [0.9e-3, 1.1e-3] }   # were recorded in: report.md flags one outside

    [stage.emulator]            # a server the later stages talk to, e.g. `rig emulate`:
    verb = "rig emulate"        # started in the background, ready once the path ``ready``
    background = true           # exists, stopped when the run ends
    ready = "${workspace}/runs/pea0"

A key is the option as typed on the command line (``plant-arg``, not ``plant_arg``): ``true``
passes a flag, ``false`` omits it, a list repeats the option. So a recipe is exactly the
commands a user would type, and what a stage accepts is what its command's ``--help`` lists.
Everything is checked before any stage runs, and errors point at the recipe's line.
"""

from __future__ import annotations

import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from workbench.config import parse_value
from workbench.errors import ConfigError

RESERVED = ("verb", "args", "note", "background", "ready", "accept-exit", "matrix", "expect")
BUILTINS = ("workspace",)  # variables the runner provides: ${workspace} is its absolute root
STAGE_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_-]*$")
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
                    out += [f"--{key}", _text(item)]
            else:
                out += [f"--{key}", _text(value)]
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
        return [_text(v) for v in value] if isinstance(value, list) else [_text(value)]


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


def _text(value: Any) -> str:
    if isinstance(value, float) and value.is_integer():
        return repr(value)
    return str(value)


class _Lines:
    """Line numbers of stage headers and keys (tomllib keeps none)."""

    HEADER = re.compile(r"^\s*\[\s*([A-Za-z0-9_.\-\"]+)\s*\]\s*(#.*)?$")
    KEY = re.compile(r"^\s*([A-Za-z0-9_\-]+)\s*=")

    def __init__(self, text: str):
        self.table: dict[str, int] = {}
        self.keys: dict[tuple[str, str], int] = {}
        current = ""
        for number, line in enumerate(text.splitlines(), start=1):
            if m := self.HEADER.match(line):
                current = m.group(1).replace('"', "")
                self.table.setdefault(current, number)
            elif (m := self.KEY.match(line)) and current:
                self.keys.setdefault((current, m.group(1)), number)

    def of(self, table: str, key: str | None = None) -> int:
        if key is not None and (table, key) in self.keys:
            return self.keys[(table, key)]
        return self.table.get(table, 0)


def load(path: Path, verbs: Mapping[str, Verb], overrides: Mapping[str, str] | None = None,
         *, builtins: Mapping[str, Any] | None = None) -> Recipe:
    """Parse, substitute and check a recipe against the commands' own options.

    ``overrides`` are ``--set`` pairs: ``NAME=VALUE`` sets a variable, ``STAGE.KEY=VALUE`` one
    stage's option. An override nothing reads is an error, like an unknown key in the file.
    """
    path = Path(path)
    data, lines = _read(path)

    def where(table: str, key: str | None = None) -> str:
        n = lines.of(table, key)
        return f"{path}:{n}" if n else str(path)

    name, description = _header(data, path, where)
    variables, stage_sets = _variables(data, overrides or {}, builtins or {}, path, where)
    tables = data.get("stage", {})
    if not isinstance(tables, dict):
        raise RecipeError(f"{where('stage')}: 'stage' must hold tables, one per stage: "
                          "[stage.NAME] with verb = \"…\"")
    if not tables:
        raise RecipeError(f"{path}: no stages; add a [stage.NAME] table with verb = \"…\"")
    used: set[str] = set()
    stages = [stage for sname, table in tables.items()
              for stage in _expand(sname, table, verbs, stage_sets.pop(sname, {}), variables,
                                   used, where, lines)]
    if stage_sets:
        stage = sorted(stage_sets)[0]
        raise RecipeError(f"--set {stage}.…: {path} has no stage {stage!r}; its stages are "
                          f"{', '.join(tables)}")
    unused = sorted(set(variables) - used - set(BUILTINS))
    if unused:
        raise RecipeError(f"{where('vars', unused[0])}: variable {unused[0]!r} is read by no "
                          "stage; use it as \"${" + unused[0] + "}\" or remove it")
    return Recipe(path=path, name=name, description=description, stages=tuple(stages),
                  vars={k: v for k, v in variables.items() if k not in BUILTINS})


def _read(path: Path) -> tuple[dict, _Lines]:
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise RecipeError(f"cannot read recipe {path}: "
                          f"{getattr(exc, 'strerror', None) or exc}") from exc
    try:
        return tomllib.loads(text), _Lines(text)
    except tomllib.TOMLDecodeError as exc:
        raise RecipeError(f"{path}: not valid TOML: {exc}") from exc


def _header(data: dict, path: Path, where) -> tuple[str, str]:
    """The [pipeline] table: (name, description); nothing else at the top level."""
    unknown = set(data) - {"pipeline", "vars", "stage"}
    if unknown:
        key = sorted(unknown)[0]
        raise RecipeError(f"{where(key)}: unknown table [{key}]; a recipe has [pipeline], "
                          "[vars] and [stage.NAME] tables")
    head = data.get("pipeline", {})
    if not isinstance(head, dict):
        raise RecipeError(f"{where('pipeline')}: [pipeline] is a table")
    name = str(head.get("name") or path.stem)
    if not STAGE_NAME.match(name):
        raise RecipeError(f"{where('pipeline', 'name')}: pipeline name {name!r} must be letters, "
                          "digits, - or _")
    extra = sorted(set(head) - {"name", "description"})
    if extra:
        raise RecipeError(f"{where('pipeline', extra[0])}: [pipeline] has no key {extra[0]!r} "
                          "(it has name, description)")
    return name, str(head.get("description", ""))


def _variables(data: dict, overrides: Mapping[str, str], builtins: Mapping[str, Any], path: Path,
               where) -> tuple[dict[str, Any], dict[str, dict[str, Any]]]:
    """[vars] with ``--set NAME=VALUE`` applied and variables substituted into each other,
    and the ``--set STAGE.OPTION=VALUE`` overrides by stage."""
    variables = data.get("vars", {})
    if not isinstance(variables, dict):
        raise RecipeError(f"{where('vars')}: [vars] is a table of NAME = value")
    variables = dict(variables)
    taken = sorted(set(variables) & set(BUILTINS))
    if taken:
        raise RecipeError(f"{where('vars', taken[0])}: ${{{taken[0]}}} is provided by the runner; "
                          "name the variable otherwise")
    stage_sets: dict[str, dict[str, Any]] = {}
    for key, raw in overrides.items():
        stage, dot, option = key.partition(".")
        if dot:
            stage_sets.setdefault(stage, {})[option] = parse_value(raw)
        elif key in variables:
            variables[key] = parse_value(raw)
        else:
            known = ", ".join(sorted(variables)) or "none"
            raise RecipeError(f"--set {key}={raw}: {path} has no variable {key!r} (variables: "
                              f"{known}); a stage option is set as STAGE.OPTION=VALUE")
    variables.update(builtins)
    for var, value in list(variables.items()):  # a variable may use the builtins and earlier ones
        if isinstance(value, str) and VAR.search(value):
            def known(m, var=var):
                if m.group(1) not in variables or m.group(1) == var:
                    raise RecipeError(f"{where('vars', var)}: variable {var!r} uses "
                                      f"${{{m.group(1)}}}, which is not defined before it")
                return _text(variables[m.group(1)])
            variables[var] = VAR.sub(known, value)
    return variables, stage_sets


def _check_options(sname: str, verb: Verb, options: Mapping[str, Any], tag: str, where) -> None:
    """Every key an option the command takes, flags as booleans, lists only where it repeats."""
    for key, value in options.items():
        if key not in verb.options:
            hint = (f" (write it as {key.replace('_', '-')!r})"
                    if key.replace("_", "-") in verb.options else "")
            raise RecipeError(f"{where(tag, key)}: stage {sname!r}: `workbench {verb.name}` "
                              f"has no option --{key}{hint}; see `workbench {verb.name} "
                              "--help`")
        if key in verb.flags and not isinstance(value, bool):
            raise RecipeError(f"{where(tag, key)}: stage {sname!r}: --{key} is a flag; write "
                              f"{key} = true or false")
        if isinstance(value, list) and key not in verb.repeatable:
            raise RecipeError(f"{where(tag, key)}: stage {sname!r}: --{key} takes one value, "
                              f"not a list; write a comma-separated string if the command "
                              "takes A,B,…")


def _substitute(value: Any, key: str, variables: Mapping[str, Any], used: set[str],
                sname: str, tag: str, where) -> Any:
    """``${NAME}`` in ``value`` (a whole-value reference keeps the variable's type)."""
    if isinstance(value, list):
        return [_substitute(v, key, variables, used, sname, tag, where) for v in value]
    if not isinstance(value, str):
        return value
    for var in VAR.findall(value):
        if var not in variables:
            raise RecipeError(f"{where(tag, key)}: stage {sname!r} uses ${{{var}}}, which "
                              f"[vars] does not define")
        used.add(var)
    whole = VAR.fullmatch(value)
    if whole:
        return variables[whole.group(1)]
    return VAR.sub(lambda m: _text(variables[m.group(1)]), value)


def _stage(sname: str, table: Any, verbs: Mapping[str, Verb], sets: Mapping[str, Any],
           variables: Mapping[str, Any], used: set[str], where, lines: _Lines) -> Stage:
    """One [stage.NAME] table, checked and substituted."""
    tag = f"stage.{sname}"
    if not STAGE_NAME.match(sname) or not isinstance(table, dict):
        raise RecipeError(f"{where(tag)}: stage names are letters, digits, - or _, and a "
                          "stage is a table")
    verb_name = table.get("verb")
    if not isinstance(verb_name, str) or verb_name not in verbs:
        raise RecipeError(f"{where(tag, 'verb')}: stage {sname!r} has "
                          f"{'no verb' if verb_name is None else f'unknown verb {verb_name!r}'}"
                          f"; the verbs are {', '.join(sorted(verbs))}")
    options = {k: v for k, v in table.items() if k not in RESERVED}
    options.update(sets)
    _check_options(sname, verbs[verb_name], options, tag, where)
    accept = table.get("accept-exit", [0])
    if not (isinstance(accept, list) and all(isinstance(c, int) for c in accept)):
        raise RecipeError(f"{where(tag, 'accept-exit')}: stage {sname!r}: accept-exit is a "
                          "list of exit codes, e.g. [0, 3] for a trial that may diverge")
    background, ready = table.get("background", False), table.get("ready")
    if not isinstance(background, bool) or (ready is not None and not background):
        raise RecipeError(f"{where(tag, 'background')}: stage {sname!r}: background is true "
                          "or false, and ready (a path that appears once the server is up) "
                          "goes with background = true")
    args = table.get("args", [])
    if isinstance(args, str):
        args = [args]
    if not isinstance(args, list):
        raise RecipeError(f"{where(tag, 'args')}: stage {sname!r}: args is a list of strings")

    def sub(value, key):
        return _substitute(value, key, variables, used, sname, tag, where)
    return Stage(name=sname, verb=verb_name, args=tuple(_text(a) for a in sub(list(args), "args")),
                 options={k: sub(v, k) for k, v in options.items()},
                 note=str(table.get("note", "")), line=lines.of(tag), background=background,
                 accept_exit=tuple(accept), ready=None if ready is None else _text(sub(ready,
                                                                                     "ready")),
                 expect=_expect(sname, table.get("expect", {}), options, tag, where))


def _mentions(value: Any) -> set[str]:
    """The ``${NAME}`` variables a table's values use."""
    if isinstance(value, dict):
        return set().union(*map(_mentions, value.values())) if value else set()
    if isinstance(value, list):
        return set().union(*map(_mentions, value)) if value else set()
    return set(VAR.findall(value)) if isinstance(value, str) else set()


def _matrix(sname: str, table: dict, variables: Mapping[str, Any], where) -> dict[str, list]:
    """A stage's [stage.NAME.matrix], checked: each key a new name with a list of distinct
    scalar values."""
    tag = f"stage.{sname}.matrix"
    matrix = table["matrix"]
    if not isinstance(matrix, dict) or not matrix:
        raise RecipeError(f"{where(tag)}: stage {sname!r}: [stage.{sname}.matrix] lists values "
                          "per variable, e.g. f = [1, 10, 50]")
    for var, values in matrix.items():
        if not VAR.fullmatch("${" + var + "}"):
            raise RecipeError(f"{where(tag, var)}: stage {sname!r}: matrix variable {var!r} "
                              "must be letters, digits or _ (it is used as ${NAME})")
        if var in variables:
            raise RecipeError(f"{where(tag, var)}: stage {sname!r}: matrix variable {var!r} is "
                              "also a [vars] variable (or provided by the runner); name it "
                              "otherwise")
        scalar = isinstance(values, list) and values and all(
            isinstance(v, (str, int, float)) and not isinstance(v, bool) for v in values)
        if not scalar or len({_text(v) for v in values}) < len(values):
            raise RecipeError(f"{where(tag, var)}: stage {sname!r}: matrix variable {var!r} "
                              "takes a list of distinct numbers or strings, e.g. "
                              f"{var} = [1, 10, 50]")
    return matrix


def _expand(sname: str, table: Any, verbs: Mapping[str, Verb], sets: Mapping[str, Any],
            variables: Mapping[str, Any], used: set[str], where, lines: _Lines) -> list[Stage]:
    """A stage, or with a ``matrix`` one stage per cell of the product of its values, named
    ``NAME[f=1,g=0]``: each a stage of its own (own cache entry, own outputs).

    A matrix key is substituted wherever the stage writes ``${key}``; a key that is also an
    option of the command the stage does not set otherwise sets it per cell (``seed = [1,
    2, 3]``).
    """
    if not isinstance(table, dict) or "matrix" not in table:
        return [_stage(sname, table, verbs, sets, variables, used, where, lines)]
    import itertools

    matrix = _matrix(sname, table, variables, where)
    verb = verbs.get(table.get("verb"))
    if verb is None:  # refused, naming the verbs
        return [_stage(sname, table, verbs, sets, variables, used, where, lines)]
    mentioned = _mentions({k: v for k, v in table.items() if k != "matrix"})
    direct = [v for v in matrix if v in verb.options and v not in table and v not in sets]
    tag = f"stage.{sname}.matrix"
    for var in matrix:
        if var in verb.options and var not in direct and var not in _mentions(
                table.get(var, sets.get(var))):
            raise RecipeError(f"{where(tag, var)}: stage {sname!r} sets --{var} both in its "
                              "matrix and as an option; keep one")
        if var not in direct and var not in mentioned:
            raise RecipeError(f"{where(tag, var)}: stage {sname!r}: matrix variable {var!r} "
                              f"is used by no option (write \"${{{var}}}\" where it goes, "
                              f"e.g. in out) and `workbench {verb.name}` has no option --{var}")
    cells = []
    for values in itertools.product(*matrix.values()):
        cell = dict(zip(matrix, values))
        body = {**table, **{v: cell[v] for v in direct}}
        stage = _stage(sname, body, verbs, sets, {**variables, **cell}, used, where, lines)
        label = ",".join(f"{k}={_text(v)}" for k, v in cell.items())
        cells.append(replace(stage, name=f"{sname}[{label}]", group=sname, cell=cell))
    used.difference_update(set(matrix) - set(variables))
    _distinct_outputs(sname, cells, verb, where)
    return cells


def _distinct_outputs(sname: str, cells: list[Stage], verb: Verb, where) -> None:
    """Refuse a matrix whose cells would write the same file or dataset."""
    seen: dict[str, str] = {}
    for cell in cells:
        for out in cell.writes(verb.io):
            if out in seen:
                key = next((k for k in (verb.io.writes if verb.io else ()) if k in
                            cell.options), None)
                raise RecipeError(
                    f"{where(f'stage.{sname}', key)}: stage {sname!r}: cells {seen[out]} and "
                    f"{cell.name} both write {out!r}; put the matrix variables in the output, "
                    f"e.g. out = \"runs/{sname}_" + "_".join(f"${{{v}}}" for v in cell.cell)
                    + '.mcap"')
            seen[out] = cell.name


def _expect(sname: str, bands: Any, options: Mapping[str, Any], tag: str,
            where) -> tuple[tuple[str, float, float], ...]:
    """``expect = { "free_run.nrmse" = [lo, hi], … }``: the bands a stage's figures were
    recorded in, each a dotted key into the JSON the stage prints with ``json = true``."""
    if not bands:
        return ()
    if not isinstance(bands, dict):
        raise RecipeError(f"{where(tag, 'expect')}: stage {sname!r}: expect is a table of "
                          "KEY = [low, high], e.g. expect = { rmse = [1e-3, 2e-3] }")
    if options.get("json") is not True:
        raise RecipeError(f"{where(tag, 'expect')}: stage {sname!r}: expect reads the figures "
                          "from the command's --json output; add json = true to the stage")
    out = []
    for key, band in bands.items():
        ok = (isinstance(band, list) and len(band) == 2
              and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in band)
              and band[0] <= band[1])
        if not ok:
            raise RecipeError(f"{where(tag, 'expect')}: stage {sname!r}: expect.{key} must be "
                              f"[low, high] with low <= high, got {band!r}")
        out.append((str(key), float(band[0]), float(band[1])))
    return tuple(out)
