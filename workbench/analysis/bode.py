"""Frequency response of an identified model, to set against the measured BLA.

Two routes, one per kind of model:

- ARX (linear): its transfer function evaluated on the unit circle,
  G(e^{jω}) = Σ_j b_j e^{−jω(nk+j)} / (1 − Σ_i a_i e^{−jω i}) — exact.
- every other family (NARMAX, GRU, ss, cascades): *simulated*, not derived from a Jacobian.
  The model is held at an operating point (the record's mean input, its history at the mean
  output), a small-signal random-phase multisine (default 10 % of the record's input σ) is
  added, and the response is the difference between that run and the unperturbed one, over
  whole periods after two transient periods, divided by the input at each excited line. The
  difference cancels the model's own settling and drift at the operating point; the small
  amplitude makes it the linearisation there, not the large-signal BLA — which `model_bla` in
  the report gives instead, from the model's free run on the measured periods. Why 10 % and not
  less: a hysteretic NARMAX has no smooth tangent at a reversal point; at 1 % of σ its response
  on a p753 model scattered by ±10 dB from line to line, at 10 % it was smooth to 0.5 dB.
"""

from __future__ import annotations

import numpy as np

TRANSIENT_PERIODS = 2
MEASURED_PERIODS = 2


def arx_response(model, lines: np.ndarray, n_period: int) -> np.ndarray:
    """ARX frequency response at DFT ``lines`` of an ``n_period``-sample period.

    Returns
    -------
    ndarray of complex, shape (F,)
        Output unit per input unit.
    """
    w = 2 * np.pi * np.asarray(lines, dtype=np.float64) / n_period
    z1 = np.exp(-1j * w)
    num = sum(b * z1**(model.config.nk + j) for j, b in enumerate(model.b))
    den = 1 - sum(a * z1**(i + 1) for i, a in enumerate(model.a))
    return np.asarray(num / den, dtype=complex)


def simulated_response(model, lines: np.ndarray, n_period: int, *, u0: float, y0: float,
                       amplitude: float, seed: int = 0) -> np.ndarray:
    """Small-signal frequency response of any model with ``simulate(u, y_init=)``.

    Parameters
    ----------
    model
        A loaded model.
    lines : ndarray of int, shape (F,)
        DFT bins of an ``n_period``-sample period to excite (0 < line < n_period/2).
    u0, y0 : float
        Operating point: constant input, and the output history the model starts from.
    amplitude : float
        Peak of the perturbation, input unit.

    Returns
    -------
    ndarray of complex, shape (F,)
        Output unit per input unit.
    """
    lines = np.asarray(lines, dtype=np.int64)
    spectrum = np.zeros(n_period // 2 + 1, dtype=complex)
    spectrum[lines] = np.exp(1j * np.random.default_rng(seed).uniform(0, 2 * np.pi, lines.size))
    x = np.fft.irfft(spectrum, n_period)
    x *= amplitude / np.max(np.abs(x))
    periods = TRANSIENT_PERIODS + MEASURED_PERIODS
    base = np.full(periods * n_period, float(u0))
    history = np.full(base.size, float(y0))
    y_base = model.simulate(base, y_init=history)
    y_pert = model.simulate(base + np.tile(x, periods), y_init=history)
    d = (y_pert - y_base)[TRANSIENT_PERIODS * n_period:].reshape(MEASURED_PERIODS, n_period)
    D = np.fft.rfft(d, axis=1).mean(axis=0)
    return D[lines] / np.fft.rfft(x)[lines]


def model_response(model, lines: np.ndarray, n_period: int, *, u: np.ndarray,
                   y: np.ndarray, rel_amplitude: float = 0.1) -> tuple[np.ndarray, str]:
    """The model's linear(ised) response and how it was obtained (``method``)."""
    if getattr(model, "family", "") == "arx":
        return arx_response(model, lines, n_period), "ARX transfer function (exact)"
    amp = rel_amplitude * float(np.std(u)) or rel_amplitude
    G = simulated_response(model, lines, n_period, u0=float(np.mean(u)), y0=float(np.mean(y)),
                           amplitude=amp)
    return G, (f"small-signal multisine simulated through the model (peak {amp:.3g}, "
               f"{rel_amplitude:.0%} of the input σ, around the mean input)")
