"""The NMPC's filtered state (``state = "filtered"``, `workbench.control.nmpc`): an estimate of
the output the predictor starts from, so that the sensor noise is not fed back through the
lags of eq. 12. It lives in the state vector ``dist`` that `nmpc_kernels.control_step` carries
from period to period (`state_vector` builds it; the model-state mode uses its first four
entries).
"""

from __future__ import annotations

import numba
import numpy as np

# The filtered state's gain α stays within these: below 0.05 the estimate would trust the model
# over hundreds of samples; above, Kalata's bias gain grows fast (β = 0.17 at α = 0.5, 0.31 at
# 0.7) and starts to fight the loop. On `p753` at 50 Hz a cap of 0.4 / 0.5 / 0.6 / 0.7 gives
# 1.99 / 1.35 / 1.20 / 1.78 nm (and fixed gains α = 1, β = 0.2 diverge): 0.5 keeps a margin.
GAIN_MIN, GAIN_MAX = 0.05, 0.5
# Where the innovations exceed 1/(1 − 0.85) ≈ 7× the noise variance the model's own error
# dominates, and the estimate hands over to the measurement, fully at 20× (α = 0.95): on `p753`
# at 100 and 200 Hz the capped filter cost 7 % and 23 % against the measured state; handed
# over, under 2 %.
HANDOVER = (0.85, 0.95)

# The slots of the state vector ``dist`` (numba reads module-level ints as constants): the mode
# (0 measured, 1 model, 2 filtered), the model state's disturbance pole, the model's ŷ(k−1), the
# disturbance d (model state) or one-step bias b (filtered state), the noise variance σ², the
# innovations' mean square S, its averaging rate 1/window, the gain's limits, the gain α in use
# and the hand-over's start and end (all in the model's normalised units).
(MODE, POLE, PREDICTED, DISTURBANCE, NOISE_VAR, INNOVATION_MS, RATE, ALPHA_MIN, ALPHA_MAX,
 ALPHA, HANDOVER_START, HANDOVER_END) = range(12)


def state_vector(mode: float, y0: float, *, pole: float = 0.0, noise: float = 0.0,
                 window: int = 300) -> np.ndarray:
    """``dist`` at rest, normalised, in the slot order above (ŷ(k−1) = y0, d = 0). S starts at
    4σ², a gain of 0.75 clipped to GAIN_MAX: at first the estimate follows the sensor, until the
    innovations say how good the model is."""
    return np.array([mode, pole, y0, 0.0, noise * noise, 4.0 * noise * noise, 1.0 / window,
                     GAIN_MIN, GAIN_MAX, 1.0, *HANDOVER])


@numba.njit(cache=True)
def update(dist, yn):
    """The filtered state's update with measurement ``yn``: an α–β filter on the model's
    one-step prediction, its gains set from the innovations. Returns the estimate ŷ(k−1|k−1).

    The model predicts p = ŷ(k−1|k−2) from the last estimate and the applied command; b, the
    model's one-step bias, is held between samples (a local linear trend around the model's
    prediction), so the prior is p + b. With the innovation ν = y − (p + b):
    ŷ = p + b + α ν and b ← b + β ν. The steady-state Kalman filter of that model with white
    sensor noise of variance σ² has the innovation variance S = σ²/(1 − α) (its gain is
    α = P⁻/(P⁻ + σ²)), so α = 1 − σ²/Ŝ with Ŝ the innovations' running mean square; β follows
    from α by Kalata's relation for the optimal α–β filter, β = 2(2 − α) − 4√(1 − α). Where the
    model predicts well the gain falls and the noise is averaged out; where it errs the gain
    rises. Where it errs by far more than the noise (α above ``dist[HANDOVER_START]``) there is nothing
    to average, and the estimate hands over to the measurement: α → 1 and b → 0 by
    ``dist[HANDOVER_END]``."""
    nu = yn - dist[PREDICTED] - dist[DISTURBANCE]
    dist[INNOVATION_MS] += dist[RATE] * (nu * nu - dist[INNOVATION_MS])
    raw = 1.0 - dist[NOISE_VAR] / dist[INNOVATION_MS] if dist[INNOVATION_MS] > 0.0 else 1.0
    a = min(dist[ALPHA_MAX], max(dist[ALPHA_MIN], raw))
    beta = 2.0 * (2.0 - a) - 4.0 * np.sqrt(1.0 - a)
    w = min(1.0, max(0.0, (raw - dist[HANDOVER_START])
                     / (dist[HANDOVER_END] - dist[HANDOVER_START])))
    a += w * (1.0 - a)
    dist[ALPHA] = a
    estimate = dist[PREDICTED] + dist[DISTURBANCE] + a * nu
    dist[DISTURBANCE] = (1.0 - w) * (dist[DISTURBANCE] + beta * nu)
    return estimate
