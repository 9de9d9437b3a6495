"""The analysis as Markdown: one section per figure of merit, figures linked when written."""

from __future__ import annotations

import numpy as np


def _fit(result: dict, unit: str) -> list[str]:
    rows = [f"| record | run | RMS [{unit}] | NRMS (RMS/σ) | NRMSE (RMS/range) % | fit % |",
            "|---|---|---|---|---|---|"]
    fit = result["analysis"]["fit"]
    for rec in fit["records"] + [{"record": "all", **fit["all"]}]:
        for kind in ("free_run", "one_step"):
            f = rec[kind]
            rows.append(f"| {rec['record']} | {kind.replace('_', '-')} | {f['rms']:.4g} | "
                        f"{f['nrms']:.4f} | {100 * f['nrmse_range']:.3f} | "
                        f"{f['fit_percent']:.2f} |")
    return ["## Fit", "", *rows, ""]


def _residuals(result: dict) -> list[str]:
    out = ["## Residual correlation", "",
           "Normalised correlations over lags 1…50 (ACF) and −50…50 (CCF, input–residual); "
           "the 95 % bound is ±1.96/√N; white / independent: Ljung–Box and cross-correlation "
           "portmanteau tests at 5 %.", "",
           "| record | residual | bound | ACF lags outside | white | CCF lags outside | "
           "independent of u |", "|---|---|---|---|---|---|---|"]
    for rec in result["analysis"]["residuals"]:
        for kind in ("one_step", "free_run"):
            c = rec[kind]
            out.append(f"| {rec['record']} | {kind.replace('_', '-')} | ±{c['bound']:.4f} | "
                       f"{100 * c['acf_outside']:.0f} % | {'yes' if c['white'] else 'no'} | "
                       f"{100 * c['ccf_outside']:.0f} % | "
                       f"{'yes' if c['independent'] else 'no'} |")
    return out + [""]


def _bla(result: dict) -> list[str]:
    b = result["analysis"]["bla"]
    if not b.get("available"):
        return ["## Best linear approximation", "", f"Not available: {b['reason']}.", ""]
    oob = b["out_of_band"]
    out = ["## Best linear approximation", "",
           f"Robust method (Pintelon & Schoukens 2012, §4.3) on {', '.join(b['records'])}: "
           f"M = {b['realisations']} realisation(s) × P = {b['periods']} period(s) of "
           f"{b['n_period']} samples ({b['transient_periods_dropped']} transient period "
           f"dropped), {b['lines']} excited lines "
           f"{b['f_hz'][0]:.4g}–{b['f_hz'][-1]:.4g} Hz.", "",
           f"- median |G| over noise level: {b['median_snr_db']:.1f} dB",
           f"- non-excited lines: output power {oob['ratio_db']:.1f} dB over its noise "
           f"({oob['bins']} bins; above 0 dB is nonlinear distortion one record can show)"]
    if "median_distortion_over_noise_db" in b:
        out.append(f"- stochastic nonlinear distortion over noise (median, excited lines): "
                   f"{b['median_distortion_over_noise_db']:.1f} dB")
    else:
        out.append("- with one realisation the stochastic nonlinear distortion at the excited "
                   "lines cannot be separated from the BLA (it is periodic too); log M ≥ 2 "
                   "multisines with other seeds and pass them all with --log")
    return out + [""]


def _bode(result: dict) -> list[str]:
    bode, b = result["analysis"]["bode"], result["analysis"]["bla"]
    out = ["## Bode: the linearised model", "",
           f"Linearised by: {bode['model_linearised']['method']}.", ""]
    if bode.get("against") == "bla":
        mag = np.array(bode["model_linearised"]["magnitude_db"]) - np.array(b["magnitude_db"])
        own = np.array(bode["model_bla"]["magnitude_db"]) - np.array(b["magnitude_db"])
        out += [f"- small-signal model − measured BLA: median |Δ| {np.median(np.abs(mag)):.2f}"
                f" dB, max {np.max(np.abs(mag)):.2f} dB",
                f"- model's BLA on the measured periods − measured BLA: median |Δ| "
                f"{np.median(np.abs(own)):.2f} dB, max {np.max(np.abs(own)):.2f} dB", ""]
    return out


def _order(result: dict) -> list[str]:
    o = result["analysis"]["arx_order"]
    if o.get("available") is False:
        return ["## ARX order selection", "", f"Not available: {o['reason']}.", ""]
    best = sorted(o["candidates"], key=lambda c: c["aic"])[:5]
    out = ["## ARX order selection", "",
           f"Least squares on {o['rows']} rows, nk = {o['nk']}; AIC selects na = "
           f"{o['aic']['na']}, nb = {o['aic']['nb']}; FPE selects na = {o['fpe']['na']}, "
           f"nb = {o['fpe']['nb']}.", "", "| na | nb | d | V | AIC | FPE |",
           "|---|---|---|---|---|---|"]
    out += [f"| {c['na']} | {c['nb']} | {c['parameters']} | {c['V']:.4g} | {c['aic']:.1f} | "
            f"{c['fpe']:.4g} |" for c in best]
    return out + [""]


def _covariance(result: dict) -> list[str]:
    c = result["analysis"]["covariance"]
    if c.get("available") is False:
        return ["## Parameter covariance", "", f"Not available: {c['reason']}.", ""]
    se = np.array([np.nan if s is None else s for s in c["std_errors"]], dtype=float)
    return ["## Parameter covariance", "",
            f"σ²(JᵀJ)⁻¹ at the kept parameters, residuals of the LM stage "
            f"'{c.get('stage', '')}' ({c['rows']} rows, {c['fitted']} of {c['parameters']} "
            f"parameters fitted; {c.get('units', '')}).", "",
            f"- σ² = {c['sigma2']:.4g}; condition number of JᵀJ {c['condition_number']:.3g};"
            f" rank {c['rank']} of {c['fitted']}",
            (f"- standard errors: median {np.median(se[np.isfinite(se)]):.3g}, max "
             f"{np.max(se[np.isfinite(se)]):.3g}" if np.isfinite(se).any()
             else "- standard errors: none finite"), ""]


def markdown(result: dict, figures: list[str] = ()) -> str:
    """The evaluation with ``--analysis`` as a Markdown report; ``figures``: file names."""
    head = [f"# Evaluation of {result['model']} ({result['family']})", "",
            f"Trained on `{result['trained_on']}`; errors in {result['unit']}.", ""]
    body = (_fit(result, result["unit"]) + _residuals(result) + _bla(result) + _bode(result)
            + _order(result) + _covariance(result))
    figs = ["## Figures", "", *[f"![{f}]({f})" for f in figures if f.endswith(".png")], ""]
    return "\n".join(head + body + (figs if figures else []))
