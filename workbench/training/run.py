"""``workbench train``: fit one model family on a dataset version and write its artifact.

The choice of family is a visible table (`FAMILIES`); each entry validates its options into
a frozen config, trains, and returns the model with its report.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from workbench.datasets import DatasetVersion
from workbench.errors import ConfigError, WorkbenchError
from workbench.models import artifacts
from workbench.models.arx import ArxConfig, ArxModel
from workbench.models.delay import input_delay
from workbench.models.features import MAX_LAG
from workbench.models.gru import GruConfig
from workbench.models.narmax import NarmaxConfig
from workbench.models.ss import SsConfig
from workbench.models.lagged import feedforward_config, multistep_config
from workbench.training.adam import AdamConfig
from workbench.training.narmax_fit import NarmaxFitConfig, fit_narmax
from workbench.training.records import Records
from workbench.training.search import SearchConfig, candidates, run_search
from workbench.workspace import Workspace

# The families trained with torch import their fitting modules when they are chosen: a NARMAX
# (Levenberg–Marquardt, numpy) or an ARX trains without torch's 1.5 s and 400 MB, and without
# torch installed at all (it is the `train` extra).
TORCH_FREE = ("narmax", "arx")


def require_torch(what: str) -> None:
    """Refuse, saying how to install it, a training that needs torch where there is none."""
    try:
        import torch  # noqa: F401
    except ModuleNotFoundError:
        raise WorkbenchError(
            f"{what} trains with PyTorch, which this installation does not have: "
            "pip install 'piezo-workbench[train]' (torch 2.13); narmax (--algorithm lm) and "
            "arx train without it") from None

Progress = Callable[[str, int, float, float], None]

# integer options and their least value: no family means anything by less (--max-iter 0
# would write the untrained initial model as if it were identified)
MINIMUM = {"na": 0, "nb": 0, "nk": 0, "ny": 0, "nu": 0, "hidden": 1, "horizon": 1,
           "max_iter": 1, "patience": 1, "window": 1, "burn_in": 0, "batch": 1}


@dataclass(frozen=True)
class TrainConfig:
    family: str
    dataset: str
    out: Path
    options: dict[str, Any] = field(default_factory=dict)
    seed: int = 0
    force: bool = False


def _take(cls, options: dict[str, Any], family: str):
    """Build ``cls`` from the options it knows; the rest stay for the next consumer."""
    names = {f.name for f in dataclasses.fields(cls)}
    mine = {k: options.pop(k) for k in list(options) if k in names}
    try:
        return cls(**mine)
    except TypeError as exc:
        raise ConfigError(f"train {family}: {exc}") from exc


LOSSES = ("simulation", "one-step")


def _loss(options, family: str, allowed: tuple[str, ...], why: str) -> str:
    """Pop ``--loss`` and check it is one this family trains on; ``why`` says what it trains
    on instead. Returns the loss (the first allowed one by default)."""
    loss = options.pop("loss", None)
    if loss is None:
        return allowed[0] if allowed else ""
    if loss not in LOSSES:
        raise ConfigError(f"--loss is {' or '.join(LOSSES)}, got {loss!r}")
    if loss not in allowed:
        raise ConfigError(f"train {family}: --loss {loss} does not apply: {why}")
    return loss


def check_options(options: dict[str, Any]) -> None:
    """Refuse an option value no family can use, naming its command-line flag."""
    for key, least in MINIMUM.items():
        value = options.get(key)
        if key in options and (isinstance(value, bool) or not isinstance(value, int)
                               or value < least):
            raise ConfigError(f"--{key.replace('_', '-')} {value!r}: must be an integer ≥ "
                              f"{least}")
    for key, positive in (("lr", True), ("l2", False)):
        value = options.get(key)
        if key in options and (isinstance(value, bool) or not isinstance(value, (int, float))
                               or not math.isfinite(value) or value < 0
                               or (positive and value == 0)):
            raise ConfigError(f"--{key} {value!r}: must be a finite number "
                              f"{'> 0' if positive else '≥ 0'}")
    windows = options.get("windows", ())
    if any(isinstance(w, bool) or not isinstance(w, int) or w < 2 for w in windows):
        raise ConfigError(f"--windows {','.join(map(str, windows))}: each simulation window "
                          "must be an integer ≥ 2 samples")


def _span(family: str, parsed) -> int:
    """Samples of history the family's regressors need before its first prediction."""
    config = parsed[0] if isinstance(parsed, tuple) else parsed
    if isinstance(config, NarmaxConfig):
        return config.lags().span
    if isinstance(config, ArxConfig):
        if config.span > MAX_LAG:
            raise ConfigError(f"train arx: lags above {MAX_LAG} samples (na={config.na}, "
                              f"nb={config.nb}, nk={config.nk}) are not an ARX model of a "
                              "piezo stage; use shorter lags or resample to a lower rate")
        return config.span
    return int(getattr(config, "span", 0))


def _parse_narmax(options, seed):
    config = _take(NarmaxConfig, options, "narmax")
    algorithm = options.pop("algorithm", "lm")
    loss = _loss(options, "narmax", LOSSES, "")
    if algorithm not in ("lm", "adam"):
        raise ConfigError(f"train narmax: --algorithm is lm or adam, got {algorithm!r}")
    if algorithm == "adam":
        require_torch("train narmax --algorithm adam")
    fit = _take(NarmaxFitConfig, options, "narmax")
    fit = dataclasses.replace(fit, seed=seed, windows=fit.windows if loss == "simulation" else ())
    window = options.pop("window", 200) if loss == "simulation" else config.na + 1
    batch = options.pop("batch", 64)
    adam = dataclasses.replace(_take(AdamConfig, options, "narmax"), seed=seed)
    return config, algorithm, fit, window, batch, adam


def _fit_narmax(ds, train, val, parsed, progress):
    config, algorithm, fit, window, batch, adam = parsed
    if algorithm == "lm":
        return fit_narmax(config, fit, train, val, stats=ds.statistics, progress=progress)
    model, _ = fit_narmax(config, dataclasses.replace(fit, windows=(), max_iter=0), train, val,
                          stats=ds.statistics)
    from workbench.training.narmax_adam import fit_narmax_adam

    report = fit_narmax_adam(model, train, val, window=window, batch=batch, adam=adam,
                             progress=lambda it, lo, v: progress and progress("adam", it, lo, v))
    return model, report


def _parse_arx(options, seed):
    _loss(options, "arx", ("one-step",), "ARX is fitted by least squares on the one-step error; "
          "for simulation-error training use narmax --form increment or ss")
    return _take(ArxConfig, options, "arx")


def _fit_arx(ds, train, val, config, progress):
    model = ArxModel.fit(config=config, segments=list(zip(train.inputs, train.outputs)),
                         rate_hz=train.rate_hz)
    return model, {"solver": "least squares (scikit-learn)"}


def _parse_gru(options, seed):
    _loss(options, "gru", ("simulation",), "a GRU feeds back no output, so its one-step "
          "prediction is its simulation; it trains on simulation error over burn-in windows")
    require_torch("train gru")
    from workbench.training.gru_fit import GruFitConfig

    config = _take(GruConfig, options, "gru")
    max_iter = options.pop("max_iter", None)
    adam = _take(AdamConfig, options, "gru")
    fit = _take(GruFitConfig, options, "gru")
    adam = dataclasses.replace(adam, seed=seed, max_iter=max_iter or fit.adam.max_iter)
    return config, dataclasses.replace(fit, adam=adam)


def _fit_gru(ds, train, val, parsed, progress):
    from workbench.training.gru_fit import fit_gru

    config, fit = parsed
    return fit_gru(config, fit, train, val,
                   progress=lambda it, lo, v: progress and progress("adam", it, lo, v))


def _parse_lagged(kind):
    def parse(options, seed):
        require_torch(f"train {kind}")
        from workbench.training.lagged_fit import LaggedFitConfig

        _loss(options, kind, (), "multistep trains on its np-step prediction error from measured "
              "history (000_ eq. 6)" if kind == "multistep" else "feedforward trains on the "
              "command error from measured histories (000_ Fig. 3)")
        hidden = options.pop("hidden", 10)
        if kind == "multistep":
            config = multistep_config(na=options.pop("na", 3), nb=options.pop("nb", 2),
                                      horizon=options.pop("horizon", 3),
                                      nk=options.pop("nk", None), hidden=hidden)
        else:
            config = feedforward_config(ny=options.pop("ny", 3), nu=options.pop("nu", 2),
                                        hidden=hidden)
        fit = _take(LaggedFitConfig, options, kind)
        if fit.algorithm == "lm":  # --max-iter and --patience count LM iterations
            lm = {"lm_iter": "max_iter", "lm_patience": "patience"}
            fit = dataclasses.replace(fit, **{k: options.pop(o) for k, o in lm.items()
                                             if o in options})
        given = {k: options.pop(k) for k in ("lr", "l2", "max_iter", "patience") if k in options}
        try:
            adam = dataclasses.replace(fit.adam, seed=seed, **given)
        except TypeError as exc:
            raise ConfigError(f"train {kind}: {exc}") from exc
        return config, dataclasses.replace(fit, adam=adam)
    return parse


def _fit_lagged(ds, train, val, parsed, progress):
    from workbench.training.lagged_fit import fit_lagged

    config, fit = parsed
    return fit_lagged(config, fit, train, val,
                      progress=lambda it, lo, v: progress and progress("adam", it, lo, v))


def _parse_cascade(options, seed):
    require_torch("train cascade")  # its fitting module holds the inverse's torch twin too
    hys_ds = options.pop("hysteresis_dataset", None)
    if not hys_ds:
        raise ConfigError("train cascade needs --hysteresis-dataset NAME@vN (a fixed-frequency "
                          "record, e.g. a 1 Hz sine) besides --dataset (varied frequencies)")
    hidden = options.pop("hidden", 5)
    hys = NarmaxConfig(na=options.pop("na", 3), nb=options.pop("nb", 2), hidden=hidden)
    dyn = NarmaxConfig(na=options.pop("dyn_na", 2), nb=options.pop("dyn_nb", 1), nk=1,
                       hidden=hidden, form="increment", creep_taus_s=())
    loss = _loss(options, "cascade", LOSSES, "")
    fit = dataclasses.replace(_take(NarmaxFitConfig, options, "cascade"), seed=seed)
    fit = dataclasses.replace(fit, windows=fit.windows if loss == "simulation" else ())
    return hys, dyn, fit, hys_ds


def _fit_cascade(ds, train, val, parsed, progress, workspace=None):
    from workbench.training.composite_fit import fit_cascade

    hys_config, dyn_config, fit, hys_ds = parsed
    hys = DatasetVersion.open(hys_ds, workspace)
    pair = (Records.from_split(hys, "train"), Records.from_split(hys, "val"))
    model, report = fit_cascade(hys_config, dyn_config, fit, pair, (train, val),
                                progress=progress)
    report["hysteresis_dataset"] = hys.id
    return model, report


def _parse_inverse(options, seed):
    config = NarmaxConfig(na=options.pop("na", 2), nb=options.pop("nb", 2),
                          hidden=options.pop("hidden", 10), creep_taus_s=(),
                          input="displacement", output="end_effector")
    require_torch("train inverse")
    from workbench.training.composite_fit import InverseFitConfig

    max_iter = options.pop("max_iter", None)  # caps F's LM stages and F⁻¹'s Adam alike
    loss = _loss(options, "inverse", LOSSES, "")  # F's criterion, as for narmax
    fit = dataclasses.replace(_take(NarmaxFitConfig, options, "inverse"), seed=seed)
    fit = dataclasses.replace(fit, windows=fit.windows if loss == "simulation" else ())
    inv = InverseFitConfig(hidden=options.pop("inverse_hidden", 10))
    if max_iter is not None:
        fit = dataclasses.replace(fit, max_iter=max_iter)
        inv = dataclasses.replace(inv, adam=dataclasses.replace(inv.adam, max_iter=max_iter * 20))
    return config, fit, inv


def _fit_inverse(ds, train, val, parsed, progress):
    from workbench.training.composite_fit import fit_inverse_motion

    config, fit, inv = parsed
    return fit_inverse_motion(config, fit, inv, train, val, progress=progress)


def _parse_ss(options, seed):
    _loss(options, "ss", ("simulation",), "the subspace-encoder method trains on the truncated "
          "simulation loss; --sections sets its horizon (1 is one step ahead)")
    require_torch("train ss")
    from workbench.training.ss_fit import SsFitConfig

    config = _take(SsConfig, options, "ss")
    return config, dataclasses.replace(_take(SsFitConfig, options, "ss"), seed=seed)


def _fit_ss(ds, train, val, parsed, progress):
    from workbench.training.ss_fit import fit_ss

    config, fit = parsed
    return fit_ss(config, fit, train, val,
                  progress=lambda it, lo, v: progress and progress(fit.algorithm, it, lo, v))


FAMILIES = {"narmax": (_parse_narmax, _fit_narmax), "ss": (_parse_ss, _fit_ss),
            "arx": (_parse_arx, _fit_arx),
            "gru": (_parse_gru, _fit_gru), "multistep": (_parse_lagged("multistep"), _fit_lagged),
            "feedforward": (_parse_lagged("feedforward"), _fit_lagged),
            "cascade": (_parse_cascade, _fit_cascade), "inverse": (_parse_inverse, _fit_inverse)}


def _records(family: str, ds: DatasetVersion, options: dict, seed: int):
    parse, _ = FAMILIES[family]
    parsed = parse(dict(options), seed)
    model_config = parsed[0] if isinstance(parsed, tuple) else parsed
    inp, out_col = getattr(model_config, "roles", ("command", "displacement"))
    return (Records.from_split(ds, "train", input=inp, output=out_col),
            Records.from_split(ds, "val", input=inp, output=out_col))


def _fit_once(config: TrainConfig, ds, options: dict, records, record, workspace):
    """Parse ``options`` for the family, train, return (model, report)."""
    parse, fit = FAMILIES[config.family]
    options = dict(options)
    parsed = parse(options, config.seed)
    if options:
        raise ConfigError(f"train {config.family}: options not used by this family: "
                          f"{', '.join('--' + k.replace('_', '-') for k in sorted(options))}")
    if config.family not in TORCH_FREE or (config.family == "narmax" and parsed[1] == "adam"):
        import torch

        torch.manual_seed(config.seed)
    extra = {"workspace": workspace} if config.family == "cascade" else {}
    return fit(ds, *records, parsed, record, **extra)


def train(config: TrainConfig, workspace: Workspace, *, progress: Progress | None = None,
          search: SearchConfig | None = None) -> dict:
    """Train ``config.family`` on the dataset (or, with ``search``, the best of a bounded
    search over its size, lags and regularisation) and write the artifact to ``config.out``."""
    if config.family not in FAMILIES:
        raise ConfigError(f"unknown model family {config.family!r}; choose "
                          f"{', '.join(FAMILIES)}")
    out = workspace.output(config.out)
    if out.exists() and not config.force:
        raise ConfigError(f"{out} exists; choose another --out or pass --force to replace it")
    if search is not None:
        candidates(config.family, config.options, search)  # refuse a bad search before loading
    options = dict(config.options)
    check_options(options)
    span = _span(config.family, FAMILIES[config.family][0](options, config.seed))
    if options:  # refused before the dataset is read
        raise ConfigError(f"train {config.family}: options not used by this family: "
                          f"{', '.join('--' + k.replace('_', '-') for k in sorted(options))}")
    ds = DatasetVersion.open(config.dataset, workspace)
    records = _records(config.family, ds, config.options, config.seed)
    records[0].require(span, what=f"train {config.family} on {ds.id}'s train split")
    started = time.perf_counter()
    history: list[list] = []  # [stage, iteration, train, validation]: the loss curves

    def record(stage, it, train_loss, val_loss):
        history.append([stage, int(it), float(train_loss), float(val_loss)])
        if progress is not None:
            progress(stage, it, train_loss, val_loss)

    options, latency = dict(config.options), None
    if config.family == "narmax":  # nk from the data once, held by every search candidate
        options, latency = _narmax_delay(options, ds, records[0])
    if search is None:
        model, report = _fit_once(config, ds, options, records, record, workspace)
    else:
        def one(options, budget_s):
            if config.family == "ss":
                options = {"time_budget_s": budget_s, **options}
            history.clear()
            model, report = _fit_once(config, ds, options, records, record, workspace)
            return model, {**report, "history": list(history)}  # this candidate's curves
        model, report = run_search(config.family, options, search, one, records[1])
    if config.family == "multistep":  # its nk was resolved while fitting
        latency = _multistep_latency(model, ds)
    train_records, val_records = records
    report = {**report, "history": report.get("history", history),
              "seconds": time.perf_counter() - started,
              "seed": config.seed,
              "train_samples": train_records.samples, "val_samples": val_records.samples}
    dataset = {"id": ds.id, "fingerprint": ds.manifest["fingerprint"], "rate_hz": ds.rate_hz,
               "columns": ds.columns, "path": workspace.relative(ds.ref.path),
               "ranges": {name: [st["min"], st["max"]] for name, st in
                          ds.manifest["statistics"]["columns"].items() if "min" in st}}
    artifacts.save(model, out, dataset=dataset, report=report, force=config.force,
                   latency=latency)
    return {"out": str(out), "family": config.family, "dataset": ds.id, "report": report,
            **({"latency": latency} if latency else {})}


def _narmax_delay(options: dict, ds, train_records) -> tuple[dict, dict]:
    """The NARMAX's options with its input delay nk, from the data unless ``--nk`` is given
    (`workbench.models.delay.input_delay`), and the reading latency the model is identified
    with: the one the dataset's plant declared, else the delay found, taken as the reading's
    (the module docstring of `workbench.models.delay` says why)."""
    residuals = None
    nk = options.get("nk")
    if nk is None:
        nk, residuals = input_delay(list(zip(train_records.inputs, train_records.outputs)))
        options = {**options, "nk": nk}
    declared = _declared_latency(ds, nk)
    if declared is not None:
        return options, declared
    how = (f"prewhitened response of lags 0…{len(residuals) - 1}: "
           f"{', '.join(f'{r:.2f}' for r in residuals)} of its peak" if residuals
           else "--nk given")
    return options, {"s": nk / ds.rate_hz, "source": "identified", "nk": nk,
                     "detail": f"input delay nk = {nk} taken as the reading's latency ({how})"}


def _multistep_latency(model, ds) -> dict:
    """The reading latency a multi-step model is identified with: the one the dataset's plant
    declared, else its latency nk in periods (found by `train multistep` from the record, or
    given with ``--nk``), taken as the reading's — as `_narmax_delay` does for the NARMAX."""
    nk = int(model.config.meta.get("nk", 0))
    declared = _declared_latency(ds, nk)
    if declared is not None:
        return declared
    how = ("the peak of the reading's correlation with the command's increments"
           if model.config.meta.get("nk_identified") else "--nk given")
    return {"s": nk / ds.rate_hz, "source": "identified", "nk": nk,
            "detail": f"latency nk = {nk} periods taken as the reading's ({how})"}


def _declared_latency(ds, nk: int) -> dict | None:
    """The latency record of the one reading latency every source of ``ds`` declared, or
    None."""
    declared = {s.get("session", {}).get("plant", {}).get("latency_s")
                for s in ds.manifest.get("sources", [])}
    if len(declared) == 1 and None not in declared:
        return {"s": float(declared.pop()), "source": "declared", "nk": nk,
                "detail": "declared by the plant the dataset was acquired on"}
    return None
