"""Model artifacts: ``models/NAME/{model.json, weights.npz, report.json}``.

Artifacts are data, not code. ``model.json`` holds the family, the resolved config, the
normalisation, the dataset version and its fingerprint, the software and git revision, and
the SHA-256 of every file and the shape of every weight array (`workbench.models.integrity`
checks them all before a model is built); ``weights.npz`` holds plain float64 arrays, read by
numpy without pickle. Loading needs neither torch nor the training code. Which class rebuilds a
family is chosen from the visible table `FAMILIES`.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Callable
from dataclasses import asdict
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np

from workbench.errors import ConfigError, LogFormatError, OutputExistsError
from workbench.models.arx import ArxConfig, ArxModel
from workbench.models.composite import CascadeModel, InverseMotionModel
from workbench.models.features import Scales
from workbench.models.gru import GruConfig, GruModel, GruScales
from workbench.models.integrity import (MANIFEST, WEIGHTS, check_files, check_shapes, listing,
                                        read_manifest, read_weights)
from workbench.models.lagged import LaggedConfig, LaggedModel
from workbench.models.narmax import NarmaxConfig, NarmaxModel, n_params
from workbench.models.ss import SsConfig, SsModel, SsScales
from workbench.provenance import software

FORMAT = "workbench-model/2"
OLD_FORMATS = ("workbench-model/1",)


def _narmax_config(doc) -> NarmaxConfig:
    cfg = doc["config"]
    return NarmaxConfig(**{**cfg, "creep_taus_s": tuple(cfg["creep_taus_s"])})


def _narmax(doc, w, prefix=""):
    config = _narmax_config(doc)
    check_shapes("narmax", w, {f"{prefix}theta": (n_params(config),)})
    return NarmaxModel(config, Scales(**doc["scales"]), float(doc["rate_hz"]),
                       w[f"{prefix}theta"])


def _arx(doc, w):
    config = ArxConfig(**doc["config"])
    check_shapes("arx", w, {"a": (config.na,), "b": (config.nb + 1,), "c": (1,)})
    return ArxModel(config, w["a"], w["b"], float(w["c"][0]), float(doc["rate_hz"]))


def _gru(doc, w):
    config = GruConfig(**doc["config"])
    h = config.hidden
    check_shapes("gru", w, {"gru.weight_ih_l0": (3 * h, 3), "gru.weight_hh_l0": (3 * h, h),
                            "gru.bias_ih_l0": (3 * h,), "gru.bias_hh_l0": (3 * h,),
                            "fc.weight": (1, h), "fc.bias": (1,)})
    return GruModel(config, GruScales(**doc["scales"]), float(doc["rate_hz"]), w,
                    second_order=doc.get("second_order"))


def _lagged(doc, w):
    c = doc["config"]
    config = LaggedConfig(c["kind"], tuple(tuple(t) for t in c["terms"]),
                          tuple(tuple(t) for t in c["targets"]), tuple(c["base"]), c["hidden"],
                          c.get("meta", {}), c.get("form", "raw"))
    d, h, nt = config.width, config.hidden, len(config.targets)
    check_shapes(config.kind, w, {"W1": (h, d), "b1": (h,), "W2": (nt, h), "b2": (nt,),
                                  "x_mean": (d,), "x_std": (d,), "t_std": (nt,)})
    return LaggedModel(config, w["x_mean"], w["x_std"], w["t_std"], w["W1"], w["b1"], w["W2"],
                       w["b2"], float(doc["rate_hz"]))


def _cascade(doc, w):
    return CascadeModel(_narmax(doc["hysteresis"], w, "hysteresis."),
                        _narmax(doc["dynamic"], w, "dynamic."))


def _inverse(doc, w):
    estimator = _narmax(doc["estimator"], w, "estimator.")
    c = estimator.config
    d, h = 1 + c.na + c.nb, w["W1"].shape[0] if w.get("W1") is not None else 0
    check_shapes("inverse", w, {"W1": (h, d), "b1": (h,), "W2": (h,), "b2": (1,),
                                "x_mean": (d,), "x_std": (d,)})
    return InverseMotionModel(estimator, w["W1"], w["b1"], w["W2"], float(w["b2"][0]),
                              w["x_mean"], w["x_std"])


def _ss(doc, w):
    """SsModel checks every array's shape against its config itself."""
    try:
        return SsModel(SsConfig(**doc["config"]), SsScales(**doc["scales"]),
                       float(doc["rate_hz"]), w)
    except ConfigError as exc:
        raise LogFormatError(str(exc)) from exc


FAMILIES: dict[str, Callable[[dict, dict], Any]] = {
    "narmax": _narmax, "arx": _arx, "gru": _gru, "multistep": _lagged, "feedforward": _lagged,
    "cascade": _cascade, "inverse": _inverse, "ss": _ss}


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
         force: bool = False, latency: dict[str, Any] | None = None) -> Path:
    """Write the artifact into a temporary folder beside ``folder`` and move it into place;
    an existing folder is replaced only with ``force``, and only once the new one is whole.

    Parameters
    ----------
    model
        A model of one of the `FAMILIES` (its ``describe()`` goes into ``model.json``).
    folder : Path
        The artifact's folder (``models/NAME``): ``model.json``, ``weights.npz`` (float64,
        pickle-free) and ``report.json``.
    dataset : dict
        What it was trained on: the version ``id`` and the columns' ``ranges`` (``command``
        [V], ``displacement`` [µm]), which bound a twin's commands.
    report : dict
        The training report (errors, timings), stored as ``report.json``.
    force : bool
        Replace an existing ``folder``.
    latency : dict, optional
        The reading latency the model was identified with (``s`` [s], ``source`` declared or
        identified, ``detail``), for the controllers that aim the stage.

    Returns
    -------
    Path
        ``folder``.
    """
    folder = Path(folder)
    if folder.exists() and not force:
        raise OutputExistsError(f"{folder} exists; choose another --out or pass --force to "
                                "replace it")
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{folder.name}-", dir=folder.parent))
    try:
        weights = {k: np.ascontiguousarray(v, dtype=np.float64)
                   for k, v in _weights(model).items()}
        np.savez(tmp / WEIGHTS, **weights)
        (tmp / "report.json").write_text(json.dumps(report, indent=1, default=_json))
        doc = {"format": FORMAT, **model.describe(), "dataset": dataset,
               **({"latency": latency} if latency is not None else {}),
               "created_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
               "software": software(), "files": listing(tmp, [WEIGHTS, "report.json"]),
               "arrays": {k: {"shape": list(v.shape), "dtype": "float64"}
                          for k, v in weights.items()}}
        (tmp / MANIFEST).write_text(json.dumps(doc, indent=1, default=_json))
        _replace(tmp, folder)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return folder


def _replace(new: Path, folder: Path) -> None:
    """Move ``new`` to ``folder``; an old folder is moved aside first and removed only after."""
    old = None
    if folder.exists():
        old = Path(tempfile.mkdtemp(prefix=f".{folder.name}-old-", dir=folder.parent))
        os.rmdir(old)
        os.rename(folder, old)
    try:
        os.rename(new, folder)
    except BaseException:
        if old is not None:
            os.rename(old, folder)
        raise
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def load(folder: Path):
    """Rebuild a model from its artifact, after `workbench.models.integrity` has checked every
    file, hash, shape and value.

    Returns
    -------
    model
        The model of the artifact's family (`NarmaxModel`, `ArxModel`, `SsModel`, …), with
        ``model.artifact`` holding ``model.json`` as a dict.

    Raises
    ------
    LogFormatError
        The folder is not a model of this version, or a file changed since training (the
        message names the file).
    """
    folder = Path(folder)
    doc = read_manifest(folder)
    meta = folder / MANIFEST
    if doc.get("format") in OLD_FORMATS:
        raise LogFormatError(f"{meta}: made by an older workbench (its weights.pt needs torch's "
                             "unpickler, which this version does not run on files it reads); "
                             "train the model again")
    if doc.get("format") != FORMAT:
        raise LogFormatError(f"{meta}: format {doc.get('format')!r} is not {FORMAT}")
    family = doc.get("family")
    if family not in FAMILIES:
        raise LogFormatError(f"{meta}: unknown model family {family!r}; known: "
                             f"{', '.join(FAMILIES)}")
    check_files(folder, doc)
    weights = read_weights(folder, doc)
    try:
        model = FAMILIES[family](doc, weights)
    except LogFormatError as exc:
        raise LogFormatError(f"{folder / WEIGHTS}: {exc}") from exc
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        what = f"missing key {exc}" if isinstance(exc, KeyError) else str(exc).splitlines()[0]
        raise LogFormatError(f"{meta}: not a valid {family} model description ({what})") from exc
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
