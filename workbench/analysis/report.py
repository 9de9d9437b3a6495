"""The whole analysis of one evaluation: fit figures, residual tests, the BLA of the periodic
multisine records against the model's linearised response, ARX order selection and the
training's parameter covariance — as one JSON-ready dict (`analyse`)."""

from __future__ import annotations

import math

import numpy as np

from workbench.analysis import bla as B
from workbench.analysis.bode import model_response
from workbench.analysis.fit import fit_figures
from workbench.analysis.order import select_arx
from workbench.analysis.residuals import correlations
from workbench.excitation import Multisine

MAX_LAG = 50  # residual correlation lags, samples
JSON_LINES = 500  # frequency lines kept in the JSON (log-spaced); figures use them too
DEFAULT_PERIOD = 4096  # samples of the small-signal multisine when no record is periodic


def periodic(record, rate_hz: float) -> dict | None:
    """A log record's multisine period: {n_period, periods, lines}, or None if not periodic.

    The period and lines are the acquisition's own (`Multisine._lines`, from the session's
    excitation parameters), so nothing is guessed from the data.
    """
    exc = (record.session or {}).get("excitation") or {}
    if exc.get("kind") != "multisine" or "duration_s" not in record.session:
        return None
    duration = float(record.session["duration_s"])
    ms = Multisine(band_hz=tuple(exc["band_hz"]), periods=exc.get("periods"))
    n_period, lines = ms._lines(rate_hz, duration)
    periods = exc.get("periods") or max(1, math.ceil(duration / 60.0))
    if periods < 2 or record.inputs.size < record.excitation_start + periods * n_period:
        return None
    return {"n_period": int(n_period), "periods": int(periods), "lines": lines}


def _thin(n: int) -> np.ndarray:
    if n <= JSON_LINES:
        return np.arange(n)
    return np.unique(np.geomspace(1, n, JSON_LINES).astype(np.int64) - 1)


def _bla_section(model, records, runs) -> dict:
    """(BLA of the measured periods — M realisations = records sharing a period and lines —,
    Bode of the model: its own BLA from its free run on those periods and its small-signal
    response at the same lines); (reason, None) when no record is periodic."""
    groups: dict = {}
    for r, (free, _) in zip(records, runs):
        p = periodic(r, model.rate_hz)
        if p is not None:
            key = (p["n_period"], p["periods"], tuple(p["lines"].tolist()))
            groups.setdefault(key, []).append((r, free))
    if not groups:
        return {"available": False, "reason": "no record is a multisine log of ≥ 2 periods "
                "(acquire --excitation multisine --periods P, P ≥ 2)"}, None
    (n_period, periods, lines), members = max(groups.items(), key=lambda kv: len(kv[1]))
    lines = np.array(lines)
    drop = 1 if periods >= 3 else 0  # the first period holds the transient from the hold
    cut = lambda x, r: B.periods_of(x[r.excitation_start:], n_period, periods, drop=drop)  # noqa: E731
    u = np.stack([cut(r.inputs, r) for r, _ in members])
    y = np.stack([cut(r.outputs, r) for r, _ in members])
    yf = np.stack([cut(f, r) for r, f in members])
    measured = B.robust_bla(u, y, lines)
    own = B.robust_bla(u, yf, lines)
    G, method = model_response(model, lines, n_period, u=u.ravel(), y=y.ravel())
    keep = _thin(lines.size)
    out = B.summary({k: (v[keep] if isinstance(v, np.ndarray) and v.shape == lines.shape
                         else v) for k, v in measured.items()}, model.rate_hz, n_period)
    out.update(available=True, records=[r.name for r, _ in members],
               transient_periods_dropped=drop, n_period=n_period, lines=int(lines.size))
    bode = {"f_hz": out["f_hz"], "against": "bla", "model_bla": _response(own["G"][keep]),
            "model_linearised": {**_response(G[keep]), "method": method}}
    return out, bode


def _response(G: np.ndarray) -> dict:
    return {"magnitude_db": (20 * np.log10(np.abs(G))).tolist(),
            "phase_deg": np.degrees(np.unwrap(np.angle(G))).tolist()}


def _bode_without_bla(model, records) -> dict:
    n = DEFAULT_PERIOD
    lines = np.arange(1, n // 2)
    u = np.concatenate([r.inputs[r.score_from:] for r in records])
    y = np.concatenate([r.outputs[r.score_from:] for r in records])
    G, method = model_response(model, lines, n, u=u, y=y)
    keep = _thin(lines.size)
    return {"f_hz": (lines[keep] * model.rate_hz / n).tolist(), "against": None,
            "model_linearised": {**_response(G[keep]), "method": method}}


def analyse(model, records, runs, *, training_report: dict | None = None) -> dict:
    """Every analysis of ``records`` (EvalRecord) given each one's (free run, one-step)."""
    per, acf = [], []
    for r, (free, one) in zip(records, runs):
        s = slice(r.score_from, None)
        per.append({"record": r.name, "free_run": fit_figures(free[s], r.outputs[s]),
                    "one_step": fit_figures(one[s], r.outputs[s])})
        c = {kind: correlations(x[s] - r.outputs[s], r.inputs[s], max_lag=MAX_LAG)
             for kind, x in (("one_step", one), ("free_run", free))}
        acf.append({"record": r.name, **{k: _jsonable(v) for k, v in c.items()}})
    meas = np.concatenate([r.outputs[r.score_from:] for r in records])
    total = {kind: fit_figures(np.concatenate([run[i][r.score_from:] for r, run in
                                                zip(records, runs)]), meas)
             for i, kind in enumerate(("free_run", "one_step"))}
    bla, bode = _bla_section(model, records, runs)
    try:
        order = select_arx([(r.inputs[r.score_from:], r.outputs[r.score_from:])
                            for r in records])
    except ValueError as exc:  # records too short for the grid's largest lags
        order = {"available": False, "reason": str(exc)}
    cov = (training_report or {}).get("covariance")
    return {"fit": {"all": total, "records": per}, "residuals": acf, "bla": bla,
            "bode": bode if bode is not None else _bode_without_bla(model, records),
            "arx_order": order,
            "covariance": cov if cov is not None else {
                "available": False, "reason": f"the {model.family} model was not trained by "
                "Levenberg–Marquardt (or predates the covariance summary)"}}


def _jsonable(c: dict) -> dict:
    return {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in c.items()}
