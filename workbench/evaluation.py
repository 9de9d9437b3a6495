"""``workbench evaluate``: a model judged on records it was (normally) not trained on.

Each record is run twice: one step ahead from measured history, and in free run (the model
fed only its own outputs after the first few measured samples) — the accuracy a controller
relies on. A session log is run from its start (the plant at rest) and scored on its
excitation phase; a dataset segment is run from its start and scored after the lags fill.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from workbench.datasets import DatasetVersion
from workbench.errors import ConfigError
from workbench.logs import read_log
from workbench.metrics import errors


@dataclass
class EvalRecord:
    name: str
    inputs: np.ndarray
    outputs: np.ndarray
    score_from: int
    label: str = ""
    session: dict[str, Any] = field(default_factory=dict)  # a log's session record
    excitation_start: int = 0  # first sample of the log's excitation phase


def roles(model) -> tuple[str, str]:
    """(input column, output column) of a model."""
    return model.config.roles


def _span(model) -> int:
    config = model.config
    return config.lags().span if hasattr(config, "lags") else config.span


def from_log(model, path: Path) -> EvalRecord:
    log = read_log(path)
    frame = log.frame()
    inp, out = roles(model)
    for c in (inp, out):
        if c not in frame.columns:
            raise ConfigError(f"{path}: no channel {c!r}; the model needs {inp} and {out}")
    t = frame["t_ns"].to_numpy()
    rate = (t.size - 1) / ((t[-1] - t[0]) * 1e-9) if t.size > 1 else math.nan
    if abs(rate - model.rate_hz) > 1e-3 * model.rate_hz:
        raise ConfigError(f"{path}: sampled at {rate:.6g} Hz but the model was identified at "
                          f"{model.rate_hz:.6g} Hz; resample the log into a dataset "
                          "(datasets create --resample) or identify at this rate")
    phases = log.phases.get("excitation")
    start = int(np.searchsorted(t, phases[0])) if phases else 0
    return EvalRecord(path.name, frame[inp].to_numpy(), frame[out].to_numpy(),
                      max(start, _span(model)), _label(log.session), log.session, start)


def from_dataset(model, ds: DatasetVersion, split: str) -> list[EvalRecord]:
    if abs(ds.rate_hz - model.rate_hz) > 1e-3 * model.rate_hz:
        raise ConfigError(f"dataset {ds.id} is at {ds.rate_hz:g} Hz, the model at "
                          f"{model.rate_hz:g} Hz")
    inp, out = roles(model)
    records = []
    for i, seg in enumerate(ds.split(split).segments([inp, out])):
        records.append(EvalRecord(f"{ds.id}:{split}:{i}", seg[inp], seg[out], _span(model)))
    if not records:
        raise ConfigError(f"dataset {ds.id} has no {split} split")
    return records


def _label(session: dict[str, Any]) -> str:
    exc = session.get("excitation") or {}
    if exc.get("kind") in ("sine", "triangle", "sawtooth"):
        return f"{exc['kind']} {exc.get('frequency_hz'):g} Hz"
    if exc.get("kind") in ("multisine", "chirp", "mixed-sines"):
        lo, hi = exc.get("band_hz", (None, None))
        return f"{exc['kind']} {lo:g}–{hi:g} Hz" if lo is not None else exc["kind"]
    return exc.get("kind", "")


def evaluate(model, records: list[EvalRecord], *, analysis: bool = False,
             training_report: dict | None = None, figures: Path | None = None) -> dict[str, Any]:
    """Free-run and one-step errors of every record and of all together; with ``analysis``,
    also `workbench.analysis.report.analyse` of the runs under ``"analysis"``, and with
    ``figures`` its static figures written there (file names under ``"figures"``)."""
    rows, free_all, one_all, meas_all, runs = [], [], [], [], []
    for r in records:
        if r.inputs.size <= r.score_from + 1:
            raise ConfigError(f"{r.name}: {r.inputs.size} samples are too few for this model's "
                              f"lags ({r.score_from})")
        free = model.simulate(r.inputs, y_init=r.outputs)
        one = model.predict(r.inputs, r.outputs)
        if not np.all(np.isfinite(free)):
            raise ConfigError(f"{r.name}: the model's free run diverged (non-finite output)")
        s = slice(r.score_from, None)
        rows.append({"record": r.name, "label": r.label, "one_step": errors(one[s], r.outputs[s]),
                     "free_run": errors(free[s], r.outputs[s])})
        runs.append((free, one))
        free_all.append(free[s])
        one_all.append(one[s])
        meas_all.append(r.outputs[s])
    measured = np.concatenate(meas_all)
    out = {"free_run": errors(np.concatenate(free_all), measured),
           "one_step": errors(np.concatenate(one_all), measured), "records": rows}
    if analysis:
        from workbench.analysis.report import analyse

        out["analysis"] = analyse(model, records, runs, training_report=training_report)
    if analysis and figures is not None:
        from workbench.analysis.figures import write_figures

        unit = model.artifact["dataset"]["columns"].get(roles(model)[1], "")
        out["figures"] = write_figures(figures, records, runs, out["analysis"],
                                       rate_hz=model.rate_hz, unit=unit)
    return out


def evaluate_folder(folder: Path, *, logs: list[Path] | None = None,
                    dataset: DatasetVersion | None = None, split: str = "test",
                    analysis: bool = False, figures: Path | None = None) -> dict[str, Any]:
    """The ``evaluate`` verb's stage: the model in ``folder`` on session ``logs`` (one record
    each) or on ``dataset``'s ``split``; `evaluate`'s result with the model's family, its
    training dataset and the output's unit in front.

    Parameters
    ----------
    folder : Path
        A model folder (``models/NAME``), checked file by file as it loads.
    logs : list of Path, optional
        Session logs with the model's input and output channels (scored on their excitation).
    dataset : DatasetVersion, optional
        Evaluated on its ``split`` (``train``, ``val`` or ``test``) instead of logs.
    analysis, figures
        As for `evaluate` (the training report is read from the folder's ``report.json``).
    """
    from workbench.models.artifacts import load

    if (logs is None) == (dataset is None):
        raise ConfigError("evaluate a model on session logs or on a dataset split: give one "
                          "of the two")
    model = load(folder)
    records = [from_log(model, p) for p in logs] if logs is not None else \
        from_dataset(model, dataset, split)
    if not records:
        raise ConfigError("no session log to evaluate the model on")
    trained = json.loads((folder / "report.json").read_text()) if analysis else None
    result = evaluate(model, records, analysis=analysis, training_report=trained,
                      figures=figures)
    unit = model.artifact["dataset"]["columns"].get(roles(model)[1], "")
    return {"model": str(folder), "family": model.family,
            "trained_on": model.artifact["dataset"]["id"], "unit": unit, **result}
