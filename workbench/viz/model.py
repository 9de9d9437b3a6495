"""A model artifact in Rerun: measured output against its free run and one-step prediction on
validation data, the errors, and the training loss curves (timeline ``iteration``)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import rerun as rr

from workbench.viz import entities as E

ITERATION = "iteration"


def view_model(rec, folder: Path, workspace, *, log: Path | None = None) -> dict:
    from workbench.datasets import DatasetVersion
    from workbench.evaluation import evaluate, from_dataset, from_log
    from workbench.models.artifacts import load

    model = load(folder)
    if log is not None:
        records = [from_log(model, log)]
    else:
        records = from_dataset(model, DatasetVersion.open(model.artifact["dataset"]["id"],
                                                          workspace), "val")
    rate = float(model.rate_hz)
    unit = model.artifact["dataset"]["columns"].get(model.config.roles[1], "")
    for name, label in (("measured", "measured"), ("free_run", "free run"),
                        ("one_step", "one step")):
        rec.log(f"model/output/{name}", rr.SeriesLines(names=f"{label} [{unit}]"), static=True)
    for name in ("free_run", "one_step"):
        rec.log(f"model/error/{name}", rr.SeriesLines(names=f"{name} error [{unit}]"),
                static=True)
    offset = 0
    for r in records:
        free = model.simulate(r.inputs, y_init=r.outputs)
        one = model.predict(r.inputs, r.outputs)
        t = ((offset + np.arange(r.outputs.size)) * (1e9 / rate)).astype(np.int64)
        index = [rr.TimeColumn(E.TIMELINE, duration=t.view("timedelta64[ns]"))]
        for name, values in (("measured", r.outputs), ("free_run", free), ("one_step", one)):
            rec.send_columns(f"model/output/{name}", indexes=index,
                             columns=rr.Scalars.columns(scalars=np.asarray(values, np.float64)))
        for name, values in (("free_run", free), ("one_step", one)):
            rec.send_columns(f"model/error/{name}", indexes=index,
                             columns=rr.Scalars.columns(scalars=np.asarray(values - r.outputs,
                                                                           np.float64)))
        offset += r.outputs.size
    report = json.loads((folder / "report.json").read_text())
    result = evaluate(model, records, analysis=True, training_report=report)
    history = report.get("history", [])
    if history:
        it = np.arange(len(history))
        index = [rr.TimeColumn(ITERATION, sequence=it)]
        for col, name in ((2, "train"), (3, "validation")):
            rec.send_columns(f"training/{name}", indexes=index, columns=rr.Scalars.columns(
                scalars=np.array([h[col] for h in history], dtype=np.float64)))
    text = (f"# {folder.name} ({model.family})\n\ntrained on `{model.artifact['dataset']['id']}`"
            f", shown on {'`' + log.name + '`' if log else 'its validation split'}\n\n"
            f"| | RMS [{unit}] | NRMSE % |\n|---|---|---|\n"
            f"| free run | {result['free_run']['rmse']:.4g} | "
            f"{100 * result['free_run']['nrmse']:.3f} |\n"
            f"| one step | {result['one_step']['rmse']:.4g} | "
            f"{100 * result['one_step']['nrmse']:.3f} |\n\n"
            "Training curves: switch the time panel to the `iteration` timeline.\n\n"
            f"{_analysis_text(result, folder, model, unit)}\n\n"
            f"```json\n{json.dumps(model.artifact['config'], indent=1)}\n```")
    rec.send_columns("model/metadata",
                     indexes=[rr.TimeColumn(E.TIMELINE, duration=np.zeros(1, "timedelta64[ns]"))],
                     columns=rr.TextDocument.columns(text=[text],
                                                     media_type=[rr.MediaType.MARKDOWN]))
    return result


def _analysis_text(result: dict, folder: Path, model, unit: str) -> str:
    """The sections of `workbench.analysis.markdown` (fit, residual tests, BLA, Bode, ARX
    order, covariance), without their report header."""
    from workbench.analysis.markdown import markdown

    doc = markdown({"model": folder.name, "family": model.family, "unit": unit,
                    "trained_on": model.artifact["dataset"]["id"], **result})
    return "## Fit" + doc.split("\n## Fit", 1)[1]


class TrainingSink:
    """Loss curves streamed while a model trains (``workbench train --viewer``): a few
    points per second at most, so one log call per point is fine here."""

    def __init__(self, rec):
        self.rec, self.n = rec, 0

    def __call__(self, stage: str, iteration: int, train: float, val: float) -> None:
        self.rec.set_time(ITERATION, sequence=self.n)
        self.rec.log("training/train", rr.Scalars(float(train)))
        self.rec.log("training/validation", rr.Scalars(float(val)))
        self.rec.log("training/stage", rr.TextLog(f"{stage} iteration {iteration}"))
        self.n += 1
