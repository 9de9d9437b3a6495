"""Model artifacts: ``models/NAME/{model.json, weights.pt, report.json}``.

Artifacts are data, not code. ``model.json`` holds the family, the resolved config, the
normalisation, the dataset version and its fingerprint, the software and git revision;
``weights.pt`` holds plain tensors only and is read with ``torch.load(weights_only=True)``,
so loading a model someone sent can never execute a pickled object. Which class rebuilds a
family is chosen from the visible table `FAMILIES`.
"""

from __future__ import annotations

import json
import os
import pickle
import shutil
import tempfile
from dataclasses import asdict
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np
import torch

from workbench.errors import ConfigError, LogFormatError
from workbench.models.arx import ArxConfig, ArxModel
from workbench.models.composite import CascadeModel, InverseMotionModel
from workbench.models.features import Scales
from workbench.models.gru import GruConfig, GruModel, GruScales
from workbench.models.lagged import LaggedConfig, LaggedModel
from workbench.models.narmax import NarmaxConfig, NarmaxModel
from workbench.models.ss import SsConfig, SsModel, SsScales
from workbench.provenance import software

FORMAT = "workbench-model/1"


def _narmax(doc, w):
    cfg = doc["config"]
    config = NarmaxConfig(**{**cfg, "creep_taus_s": tuple(cfg["creep_taus_s"])})
    return NarmaxModel(config, Scales(**doc["scales"]), doc["rate_hz"], w["theta"])


def _arx(doc, w):
    return ArxModel(ArxConfig(**doc["config"]), w["a"], w["b"], float(w["c"][0]), doc["rate_hz"])


def _gru(doc, w):
    return GruModel(GruConfig(**doc["config"]), GruScales(**doc["scales"]), doc["rate_hz"], w,
                    second_order=doc.get("second_order"))


def _lagged(doc, w):
    c = doc["config"]
    config = LaggedConfig(c["kind"], tuple(tuple(t) for t in c["terms"]),
                          tuple(tuple(t) for t in c["targets"]), tuple(c["base"]), c["hidden"],
                          c.get("meta", {}))
    return LaggedModel(config, w["x_mean"], w["x_std"], w["t_std"], w["W1"], w["b1"], w["W2"],
                       w["b2"], doc["rate_hz"])


def _cascade(doc, w):
    return CascadeModel(_narmax(doc["hysteresis"], {"theta": w["hysteresis.theta"]}),
                        _narmax(doc["dynamic"], {"theta": w["dynamic.theta"]}))


def _inverse(doc, w):
    return InverseMotionModel(_narmax(doc["estimator"], {"theta": w["estimator.theta"]}),
                              w["W1"], w["b1"], w["W2"], float(w["b2"][0]), w["x_mean"],
                              w["x_std"])


def _ss(doc, w):
    return SsModel(SsConfig(**doc["config"]), SsScales(**doc["scales"]), doc["rate_hz"], w)


FAMILIES = {"narmax": _narmax, "arx": _arx, "gru": _gru, "multistep": _lagged,
            "feedforward": _lagged, "cascade": _cascade, "inverse": _inverse, "ss": _ss}


def _weights(model) -> dict[str, np.ndarray]:
    match model:
        case NarmaxModel():
            return {"theta": model.theta}
        case ArxModel():
            return {"a": model.a, "b": model.b, "c": np.array([model.c])}
        case GruModel():
            return model.weights
        case SsModel():
            return dict(model.weights)
        case LaggedModel():
            return {k: getattr(model, k) for k in ("W1", "b1", "W2", "b2", "x_mean", "x_std",
                                                   "t_std")}
        case CascadeModel():
            return {"hysteresis.theta": model.hysteresis.theta,
                    "dynamic.theta": model.dynamic.theta}
        case InverseMotionModel():
            return {"estimator.theta": model.estimator.theta, "W1": model.W1, "b1": model.b1,
                    "W2": model.W2, "b2": np.array([model.b2]), "x_mean": model.x_mean,
                    "x_std": model.x_std}
    raise TypeError(f"no artifact layout for {type(model).__name__}")


def save(model, folder: Path, *, dataset: dict[str, Any], report: dict[str, Any],
         force: bool = False) -> Path:
    """Write the artifact atomically (a temporary folder renamed into place)."""
    folder = Path(folder)
    if folder.exists() and not force:
        raise ConfigError(f"{folder} exists; choose another --out or pass --force to replace it")
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{folder.name}-", dir=folder.parent))
    try:
        doc = {"format": FORMAT, **model.describe(), "dataset": dataset,
               "created_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
               "software": software()}
        (tmp / "model.json").write_text(json.dumps(doc, indent=1, default=_json))
        torch.save({k: torch.as_tensor(np.asarray(v, dtype=np.float64))
                    for k, v in _weights(model).items()}, tmp / "weights.pt")
        (tmp / "report.json").write_text(json.dumps(report, indent=1, default=_json))
        if folder.exists():
            shutil.rmtree(folder)
        os.rename(tmp, folder)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return folder


def load(folder: Path):
    """Rebuild a model from its artifact; refuses anything but plain tensors."""
    folder = Path(folder)
    meta = folder / "model.json"
    if not meta.is_file():
        raise ConfigError(f"{folder}: no model.json; is it a model folder (models/NAME)?")
    try:
        doc = json.loads(meta.read_text())
    except ValueError as exc:
        raise LogFormatError(f"{meta}: not JSON ({exc})") from exc
    if doc.get("format") != FORMAT:
        raise LogFormatError(f"{meta}: format {doc.get('format')!r} is not {FORMAT}")
    family = doc.get("family")
    if family not in FAMILIES:
        raise LogFormatError(f"{meta}: unknown model family {family!r}; known: "
                             f"{', '.join(FAMILIES)}")
    try:
        raw = torch.load(folder / "weights.pt", weights_only=True, map_location="cpu")
    except (pickle.UnpicklingError, RuntimeError, EOFError) as exc:
        raise LogFormatError(f"{folder / 'weights.pt'}: refused — weights must be plain tensors "
                             f"(torch.load weights_only): {str(exc).splitlines()[0]}") from exc
    if not isinstance(raw, dict) or not all(isinstance(v, torch.Tensor) for v in raw.values()):
        raise LogFormatError(f"{folder / 'weights.pt'}: expected a dict of tensors")
    weights = {k: v.to(torch.float64).numpy() for k, v in raw.items()}
    model = FAMILIES[family](doc, weights)
    model.artifact = doc
    return model


def _json(value):
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    if hasattr(value, "__dataclass_fields__"):
        return asdict(value)
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")
