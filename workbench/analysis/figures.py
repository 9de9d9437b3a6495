"""Static figures for the reports (PNG and SVG, matplotlib's Agg backend): the free run
against the measurement, its error, the hysteresis loop y against u, and the Bode plot of the
linearised model against the measured BLA. matplotlib is imported here only, and this module
only when figures are asked for (``evaluate --figures DIR``)."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np

NAMES = ("free_run", "error", "hysteresis", "bode")  # as in workbench.analysis.folder.FILES


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _save(fig, folder: Path, name: str) -> list[str]:
    """Write NAME.png and NAME.svg whole or not at all (temporary file, then rename)."""
    written = []
    for ext in ("png", "svg"):
        fd, tmp = tempfile.mkstemp(prefix=f".{name}-", suffix=f".{ext}", dir=folder)
        os.close(fd)
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp's 0600 is not what a report should be
        try:
            fig.savefig(tmp, format=ext, dpi=120)
            os.replace(tmp, folder / f"{name}.{ext}")
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)
        written.append(f"{name}.{ext}")
    return written


def _time_figures(plt, record, free, rate_hz, unit):
    s = slice(record.score_from, None)
    t = np.arange(record.outputs.size)[s] / rate_hz
    fig1, ax = plt.subplots(figsize=(8, 3.2), layout="constrained")
    ax.plot(t, record.outputs[s], lw=1.0, label="measured")
    ax.plot(t, free[s], lw=0.8, label="free run")
    ax.set(xlabel="time [s]", ylabel=f"output [{unit}]", title=f"{record.name}: free run")
    ax.legend(loc="upper right")
    fig2, ax = plt.subplots(figsize=(8, 2.6), layout="constrained")
    ax.plot(t, free[s] - record.outputs[s], lw=0.8, color="C3")
    ax.set(xlabel="time [s]", ylabel=f"error [{unit}]", title="free-run error (model − measured)")
    fig3, ax = plt.subplots(figsize=(4.8, 4.2), layout="constrained")
    ax.plot(record.inputs[s], record.outputs[s], lw=0.6, label="measured")
    ax.plot(record.inputs[s], free[s], lw=0.6, label="free run")
    ax.set(xlabel="input", ylabel=f"output [{unit}]", title="hysteresis loop")
    ax.legend(loc="upper left")
    return fig1, fig2, fig3


def _bode_figure(plt, analysis: dict, unit: str):
    bode, bla = analysis["bode"], analysis["bla"]
    f = np.array(bode["f_hz"])
    fig, (am, ap) = plt.subplots(2, 1, figsize=(7, 5.5), sharex=True, layout="constrained")
    if bode.get("against") == "bla":
        am.semilogx(f, bla["magnitude_db"], "C0", lw=1.2, label="measured BLA")
        am.semilogx(f, bla["noise_db"], "C7", lw=0.8, ls=":", label="noise level")
        if "distortion_db" in bla:
            am.semilogx(f, bla["distortion_db"], "C3", lw=0.8, ls="--",
                        label="nonlinear distortion")
        ap.semilogx(f, bla["phase_deg"], "C0", lw=1.2)
        am.semilogx(f, bode["model_bla"]["magnitude_db"], "C1", lw=0.8,
                    label="model BLA (free run)")
        ap.semilogx(f, bode["model_bla"]["phase_deg"], "C1", lw=0.8)
    lin = bode["model_linearised"]
    am.semilogx(f, lin["magnitude_db"], "C2", lw=0.9, ls="-.", label="model, small signal")
    ap.semilogx(f, lin["phase_deg"], "C2", lw=0.9, ls="-.")
    am.set(ylabel=f"|G| [dB {unit}/input unit]", title="Bode: linearised model against the BLA")
    ap.set(xlabel="frequency [Hz]", ylabel="phase [deg]")
    am.legend(loc="lower left", fontsize=8)
    for a in (am, ap):
        a.grid(True, which="both", lw=0.3)
    return fig


def write_figures(folder: Path, records, runs, analysis: dict, *, rate_hz: float,
                  unit: str) -> list[str]:
    """The four figures of the first record (Bode: of the whole analysis) into ``folder``.

    Returns
    -------
    list of str
        The file names written (PNG and SVG of each of `NAMES`).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder.mkdir(parents=True, exist_ok=True)
    figs = [*_time_figures(plt, records[0], runs[0][0], rate_hz, unit),
            _bode_figure(plt, analysis, unit)]
    written = []
    try:
        for name, fig in zip(NAMES, figs):
            written += _save(fig, folder, name)
    finally:
        for fig in figs:
            plt.close(fig)
    return written
