"""A stage's ``[stage.NAME.matrix]``: one stage per cell of the product of its values.

    [stage.track]
    verb = "trial"
    controller = "${c}"
    frequency = "${f}"
    out = "runs/track_${c}_${f}.mcap"
    [stage.track.matrix]
    c = ["pid", "nmpc"]
    f = [1, 10, 50]

Each cell is a stage of its own, ``track[c=pid,f=1]``: its own cache entry and outputs, which
must differ between cells. A matrix key that is an option of the command (``seed = [1, 2]``)
sets it per cell without a ``${seed}``.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Mapping
from dataclasses import replace
from typing import Any

from workbench.pipeline.recipe_model import VAR, RecipeError, Stage, Verb, text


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
        if not scalar or len({text(v) for v in values}) < len(values):
            raise RecipeError(f"{where(tag, var)}: stage {sname!r}: matrix variable {var!r} "
                              "takes a list of distinct numbers or strings, e.g. "
                              f"{var} = [1, 10, 50]")
    return matrix


def expand(sname: str, table: Any, verbs: Mapping[str, Verb], sets: Mapping[str, Any],
           variables: Mapping[str, Any], used: set[str], where,
           build: Callable[[Any, Mapping[str, Any]], Stage]) -> list[Stage]:
    """A stage, or with a ``matrix`` one stage per cell of the product of its values, named
    ``NAME[f=1,g=0]``: each a stage of its own (own cache entry, own outputs).

    A matrix key is substituted wherever the stage writes ``${key}``; a key that is also an
    option of the command the stage does not set otherwise sets it per cell (``seed = [1,
    2, 3]``). ``build(table, variables)`` makes one stage of a table (`recipe._stage`); the
    ``${NAME}`` variables it substitutes are added to ``used``.
    """
    if not isinstance(table, dict) or "matrix" not in table:
        return [build(table, variables)]
    matrix = _matrix(sname, table, variables, where)
    verb = verbs.get(table.get("verb"))
    if verb is None:  # refused, naming the verbs
        return [build(table, variables)]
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
        stage = build(body, {**variables, **cell})
        label = ",".join(f"{k}={text(v)}" for k, v in cell.items())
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
