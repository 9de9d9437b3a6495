"""``report.md`` of a pipeline run: what ran, what was reused, every stage's tables, the notes
that set them beside the papers' figures, and links to the recordings."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from workbench.pipeline.cells import matrix_tables
from workbench.pipeline.recipe import Recipe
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
        if r.outputs:
            lines += ["Outputs: " + ", ".join(_link(run_dir, ws, o) for o in r.outputs), ""]
    path = run_dir / "report.md"
    tmp = path.with_name(".report.md.tmp")
    tmp.write_text("\n".join(lines))
    os.replace(tmp, path)
    return path
