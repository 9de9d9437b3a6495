"""The table ``report.md`` gathers a matrix stage's cells into: one row per cell, its matrix
values, status, and — for a cell that wrote a trial log — the tracking metrics the trial
recorded in its log's end record (the same figures `workbench metrics` prints)."""

from __future__ import annotations

import os
from pathlib import Path

from workbench.pipeline.recipe_model import Recipe
from workbench.pipeline.results import StageResult
from workbench.workspace import Workspace

METRICS = (("rmse", "RMS (um)"), ("max", "MAX (um)"), ("mae", "MAE (um)"),
           ("rrmse", "RRMSE %"))


def _trial_metrics(path: Path) -> dict | None:
    """The metrics a trial log's end record holds, or None (not a finished trial log)."""
    from workbench.errors import WorkbenchError
    from workbench.logs import read_log

    try:
        end = read_log(path, topics=set()).end or {}
    except (OSError, ValueError, WorkbenchError):
        return None
    metrics = end.get("metrics")
    return {**metrics, "trial": end.get("status", "?")} if isinstance(metrics, dict) else None


def matrix_tables(run_dir: Path, recipe: Recipe, results: list[StageResult],
                  ws: Workspace) -> list[str]:
    """Markdown lines: per matrix stage, ``## NAME — matrix`` and its table."""
    by_name = {r.name: r for r in results}
    groups: dict[str, list] = {}
    for stage in recipe.stages:
        if stage.group:
            groups.setdefault(stage.group, []).append(stage)
    lines: list[str] = []
    for group, cells in groups.items():
        variables = list(cells[0].cell)
        rows, with_metrics = [], False
        for stage in cells:
            r = by_name[stage.name]
            logs = [o for o in r.outputs if o.endswith(".mcap")]
            m = _trial_metrics(ws.output(logs[0])) if logs and r.status in ("ran", "cached") \
                else None
            with_metrics |= m is not None
            links = ", ".join(f"[{o}]({os.path.relpath(ws.output(o), run_dir)})"
                              for o in r.outputs if not o.startswith("dataset:"))
            rows.append(([str(stage.cell[v]) for v in variables], r.status, m, links))
        head = [*variables, "status", *([h for _, h in METRICS] + ["trial"] if with_metrics
                                         else []), "outputs"]
        lines += [f"## {group} — matrix of {len(cells)} cells", "",
                  "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for values, status, m, links in rows:
            figures = ([f"{m[k]:.4g}" for k, _ in METRICS] + [m["trial"]] if m else
                       ["—"] * (len(METRICS) + 1)) if with_metrics else []
            lines.append("| " + " | ".join([*values, status, *figures, links]) + " |")
        lines.append("")
    return lines
