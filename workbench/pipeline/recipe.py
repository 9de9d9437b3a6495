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
from pathlib import Path
from typing import Any

from workbench.config import parse_value
from workbench.pipeline.matrix import expand
from workbench.pipeline.recipe_model import VAR, Recipe, RecipeError, Stage, Verb, text

RESERVED = ("verb", "args", "note", "background", "ready", "accept-exit", "matrix", "expect")
BUILTINS = ("workspace",)  # variables the runner provides: ${workspace} is its absolute root
STAGE_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_-]*$")


class _Lines:
    """Line numbers of stage headers and keys (tomllib keeps none)."""

    HEADER = re.compile(r"^\s*\[\s*([A-Za-z0-9_.\-\"]+)\s*\]\s*(#.*)?$")
    KEY = re.compile(r"^\s*([A-Za-z0-9_\-]+)\s*=")

    def __init__(self, source: str):
        self.table: dict[str, int] = {}
        self.keys: dict[tuple[str, str], int] = {}
        current = ""
        for number, line in enumerate(source.splitlines(), start=1):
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

    def stages_of(sname: str, table: Any) -> list[Stage]:
        sets = stage_sets.pop(sname, {})
        return expand(sname, table, verbs, sets, variables, used, where,
                      lambda body, values: _stage(sname, body, verbs, sets, values, used, where,
                                                  lines))
    stages = [stage for sname, table in tables.items() for stage in stages_of(sname, table)]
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
        source = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise RecipeError(f"cannot read recipe {path}: "
                          f"{getattr(exc, 'strerror', None) or exc}") from exc
    try:
        return tomllib.loads(source), _Lines(source)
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
                return text(variables[m.group(1)])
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
    return VAR.sub(lambda m: text(variables[m.group(1)]), value)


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
    return Stage(name=sname, verb=verb_name, args=tuple(text(a) for a in sub(list(args), "args")),
                 options={k: sub(v, k) for k, v in options.items()},
                 note=str(table.get("note", "")), line=lines.of(tag), background=background,
                 accept_exit=tuple(accept), ready=None if ready is None else text(sub(ready,
                                                                                     "ready")),
                 expect=_expect(sname, table.get("expect", {}), options, tag, where))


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
