"""Open-loop inverse feedforward: an inverse model (displacement → command) fed the reference.

The baseline of `003_…`'s u_ann: a GRU identified as an inverse model (`workbench train gru
--inverse`) maps the reference r(k) — its value, increment and |increment|, as in training —
to the command u(k). No feedback: what the inverse model gets wrong (creep, drift, its own
error) stays in the displacement. The GRU's state is warmed up on the rest position first, as
training warms every window up with a burn-in.

A GRU's recurrent dynamics belong to the rate it was identified at (10 kHz in `003_…`, whose
loop ran at 1 kHz): at a control rate that divides it, `GruInverse` steps the model
rate_model/rate_control times per control period through the linearly interpolated reference.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from workbench.control.base import ControllerBase, Limits, internal
from workbench.errors import ConfigError
from workbench.models.gru import GruModel, run_gru

BURN_IN = 256  # model steps at the rest position before the first control step
CHANNELS = (internal("inverse_output", "V", "the inverse model's command before limits"),)


def substeps(model_rate_hz: float, control_rate_hz: float) -> int:
    """GRU steps per control period.

    Parameters
    ----------
    model_rate_hz : float
        The rate the GRU was identified at [Hz].
    control_rate_hz : float
        The control rate [Hz]; it must divide ``model_rate_hz`` (refused otherwise, with a
        rate that does).
    """
    ratio = model_rate_hz / control_rate_hz
    n = round(ratio)
    if n < 1 or not math.isclose(ratio, n, rel_tol=1e-9):
        raise ConfigError(f"the GRU was identified at {model_rate_hz:g} Hz; the control rate "
                          f"{control_rate_hz:g} Hz must divide it (e.g. --rate "
                          f"{model_rate_hz / max(1, math.ceil(ratio)):g})")
    return n


@numba.njit(cache=True)
def _substeps(W_ih, W_hh, b_ih, b_hh, w_fc, b_fc, h, x, r_prev, r, x_mean, x_std, dx_std):
    """Feed r(k−1) → r(k) linearly in ``x.shape[0]`` model steps (features as in training:
    value, increment, |increment|, normalised) and return the last normalised output."""
    n = x.shape[0]
    inc = (r - r_prev) / n
    for i in range(n):
        v = r_prev + inc * (i + 1)
        x[i, 0] = (v - x_mean) / x_std
        x[i, 1] = inc / dx_std
        x[i, 2] = abs(inc) / dx_std
    return run_gru(W_ih, W_hh, b_ih, b_hh, w_fc, b_fc, x, h)[n - 1]


class GruInverse:
    """u_ann(k) from r(k): a GRU inverse model stepped at its own rate."""

    def __init__(self, model, control_rate_hz: float):
        if not isinstance(model, GruModel) or \
                tuple(model.config.roles) != ("displacement", "command"):
            raise ConfigError("this controller needs an inverse model from displacement to "
                              "command: `workbench train gru --inverse …`")
        self.sub = substeps(model.rate_hz, control_rate_hz)
        self._w = model.kernel_weights()
        self.s = model.scales
        self.h = np.zeros(model.config.hidden)
        self._x = np.zeros((self.sub, 3))

    def reset(self, r: float) -> float:
        """Burn the GRU in on a constant reference ``r`` [µm]; returns its command there [V]."""
        s = self.s
        x = np.zeros((BURN_IN, 3))
        x[:, 0] = (r - s.x_mean) / s.x_std
        self.h[:] = 0.0
        self.r_prev = r
        return float(run_gru(*self._w, x, self.h)[-1]) * s.y_std + s.y_mean

    def __call__(self, r: float) -> float:
        s = self.s
        out = _substeps(*self._w, self.h, self._x, self.r_prev, r, s.x_mean, s.x_std, s.dx_std)
        self.r_prev = r
        return float(out) * s.y_std + s.y_mean


class InverseFeedforward(ControllerBase):
    """Open-loop feedforward: the command is the inverse GRU's output for the reference
    (`003_…`'s feedforward alone), at ``rate_hz`` [Hz] within ``limits`` [V]."""

    name = "feedforward"
    channels = CHANNELS
    preview = 1

    def __init__(self, model, limits: Limits, rate_hz: float):
        self.ann = GruInverse(model, rate_hz)
        self.model, self.limits = model, limits
        self.internals = {"inverse_output": 0.0}

    def reset(self, *, measurement: float, command: float) -> None:
        self.ann.reset(measurement)
        self.u = command

    def step(self, *, reference, measurement: float) -> float:
        raw = self.ann(float(reference[0]))
        self.internals["inverse_output"] = raw
        u = self.limits.clamp(raw if math.isfinite(raw) else self.u, self.u)
        self.u = u
        return u

    def describe(self) -> dict:
        return {"controller": self.name, "model_family": "gru (inverse)",
                "gru_substeps": self.ann.sub}
