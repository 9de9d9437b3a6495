"""``report.md`` of a pipeline run: what ran, what was reused, every stage's tables, the notes
that set them beside the papers' figures, and links to the recordings."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

from workbench.pipeline.cells import matrix_tables
from workbench.pipeline.recipe_model import Recipe
from workbench.pipeline.results import StageResult
from workbench.workspace import Workspace


def _link(run_dir: Path, ws: Workspace, value: str) -> str:
    if value.startswith("dataset:"):
        return f"dataset `{value[len('dataset:'):]}`"
    target = ws.output(value)
    return f"[{value}]({os.path.relpath(target, run_dir)})"


def write_report(run_dir: Path, recipe: Recipe, results: list[StageResult],
                 record: dict[str, Any], ws: Workspace) -> Path:
    lines = [f"# {recipe.name} — run {run_dir.name}", ""]
    if recipe.description:
        lines += [recipe.description.strip(), ""]
    git = record["software"]["git"]
    lines += [f"Status **{record['status']}** in {record['seconds']:.1f} s · workbench "
              f"{record['software']['workbench']} · git {str(git['revision'])[:12]}"
              f"{' (dirty)' if git.get('dirty') else ''} · recipe `{recipe.path}`", ""]
    if recipe.vars:
        lines += ["Variables: " + ", ".join(f"`{k} = {v}`" for k, v in recipe.vars.items()), ""]
    checks = {r.name: expectations(s, r) for s, r in zip(recipe.stages, results)
              if s.expect and r.status in ("ran", "cached")}
    outside = [(n, c[0]) for n, cs in checks.items() for c in cs if c[4] != "within"]
    if outside:
        lines += [f"**{len(outside)} figure(s) outside the band recorded in the recipe**: "
                  + ", ".join(f"{n}: `{k}`" for n, k in outside), ""]
    lines += ["| stage | status | seconds |", "|---|---|---:|"]
    lines += [f"| {r.name} | {r.status} | {r.seconds:.1f} |" for r in results]
    lines.append("")
    lines += matrix_tables(run_dir, recipe, results, ws)  # a matrix stage's cells, one table
    recordings = [o for r in results for o in r.outputs if o.endswith(".rrd")]
    if recordings:
        lines += ["Recordings (open with `rerun FILE.rrd`): "
                  + ", ".join(_link(run_dir, ws, o) for o in recordings), ""]
    notes = {s.name: s.note for s in recipe.stages}
    for r in results:
        if r.status in ("not selected", "not run"):
            continue
        lines += [f"## {r.name}", "", f"`{' '.join(r.command)}` — {r.status}", ""]
        if notes.get(r.name):
            lines += [notes[r.name].strip(), ""]
        tables = [ws.output(o) for o in r.outputs if o.endswith(".md")]
        tables = [p.read_text().rstrip() for p in tables if p.is_file()]
        if tables:  # the stage wrote its table as Markdown: that, not the console copy
            lines += [*tables, ""]
        elif r.stdout.strip():
            lines += ["```text", r.stdout.rstrip(), "```", ""]
        if checks.get(r.name):
            lines += expectation_table(checks[r.name])
        if r.outputs:
            lines += ["Outputs: " + ", ".join(_link(run_dir, ws, o) for o in r.outputs), ""]
    path = run_dir / "report.md"
    tmp = path.with_name(".report.md.tmp")
    tmp.write_text("\n".join(lines))
    os.replace(tmp, path)
    return path


def _output(stdout: str) -> Any:
    """A stage's --json output: all of it, or from the line where the JSON starts when the
    command printed progress before it (``compare``)."""
    starts = [0] + [i + 1 for i, ch in enumerate(stdout) if ch == "\n"]
    for start in starts:
        if stdout[start:start + 1] in ("{", "["):
            try:
                return json.loads(stdout[start:])
            except json.JSONDecodeError:
                continue
    return None


def _figure(stdout: str, key: str) -> float | None:
    """The number at dotted ``key`` of a stage's --json output; ``A / B`` is a ratio of two
    (a recipe's claim such as PID/NMPC 10.3× at 10 Hz)."""
    if "/" in key:
        a, b = (_figure(stdout, k.strip()) for k in key.split("/", 1))
        return a / b if a is not None and b else None
    value = _output(stdout)
    for part in key.split("."):
        if isinstance(value, dict) and part in value:
            value = value[part]
        elif isinstance(value, list) and part.isdigit() and int(part) < len(value):
            value = value[int(part)]
        else:
            return None
    ok = isinstance(value, (int, float)) and not isinstance(value, bool)
    return float(value) if ok else None


def expectations(stage, result: StageResult) -> list[tuple[str, float | None, float, float, str]]:
    """Each band a stage's ``expect`` records, against what the stage printed.

    Parameters
    ----------
    stage : Stage
        The recipe's stage; ``stage.expect`` holds (key, low, high) in the figure's own unit.
    result : StageResult
        Its result this run (ran or reused: a reused stage keeps its stdout).

    Returns
    -------
    list of (key, value, low, high, verdict)
        ``verdict`` is ``within``, ``OUTSIDE``, or ``missing`` (no finite number at ``key``).
    """
    out = []
    for key, lo, hi in stage.expect:
        value = _figure(result.stdout, key)
        if value is None or not math.isfinite(value):
            verdict = "missing"
        else:
            verdict = "within" if lo <= value <= hi else "OUTSIDE"
        out.append((key, value, lo, hi, verdict))
    return out


def expectation_table(checks) -> list[str]:
    """The Markdown lines of `expectations`' result: figure, value, band, verdict in bold
    when it is not ``within``."""
    lines = ["| figure | value | recorded band | |", "|---|---:|---|---|"]
    for key, value, lo, hi, verdict in checks:
        shown = "—" if value is None else f"{value:.4g}"
        lines.append(f"| `{key}` | {shown} | {lo:.4g} … {hi:.4g} | "
                     f"{'within' if verdict == 'within' else f'**{verdict}**'} |")
    return [*lines, ""]
