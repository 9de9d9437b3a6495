"""Open-loop inverse feedforward: an inverse model (displacement → command) fed the reference.

The baseline of `003_…`'s u_ann: a GRU identified as an inverse model (`workbench train gru
--inverse`) maps the reference r(k) — its value, increment and |increment|, as in training —
to the command u(k). No feedback: what the inverse model gets wrong (creep, drift, its own
error) stays in the displacement. The GRU's state is warmed up on the rest position first, as
training warms every window up with a burn-in.
"""

from __future__ import annotations

import math

import numpy as np

from workbench.control.base import Limits, internal
from workbench.errors import ConfigError
from workbench.models.gru import _run

BURN_IN = 256
CHANNELS = (internal("inverse_output", "V", "the inverse model's command before limits"),)


class InverseFeedforward:
    name = "feedforward"
    channels = CHANNELS
    preview = 1

    def __init__(self, model, limits: Limits):
        if getattr(model, "family", None) != "gru" or \
                tuple(model.config.roles) != ("displacement", "command"):
            raise ConfigError("the feedforward controller needs an inverse model from "
                              "displacement to command: `workbench train gru --inverse …`")
        self.model, self.limits = model, limits
        w = model.weights
        self._w = (w["gru.weight_ih_l0"], w["gru.weight_hh_l0"], w["gru.bias_ih_l0"],
                   w["gru.bias_hh_l0"], w["fc.weight"][0], float(w["fc.bias"][0]))
        self.s = model.scales
        self.h = np.zeros(model.config.hidden)
        self._x = np.zeros((1, 3))
        self.internals = {"inverse_output": 0.0}

    def _feed(self, r: float) -> float:
        s = self.s
        d = (r - self.r_prev) / s.dx_std
        self._x[0, 0], self._x[0, 1], self._x[0, 2] = (r - s.x_mean) / s.x_std, d, abs(d)
        self.r_prev = r
        return float(_run(*self._w, self._x, self.h)[0]) * s.y_std + s.y_mean

    def reset(self, *, measurement: float, command: float) -> None:
        self.h[:] = 0.0
        self.r_prev = measurement
        for _ in range(BURN_IN):
            self._feed(measurement)
        self.u = command

    def step(self, *, reference, measurement: float) -> float:
        raw = self._feed(float(reference[0]))
        self.internals["inverse_output"] = raw
        u = self.limits.clamp(raw if math.isfinite(raw) else self.u, self.u)
        self.u = u
        return u

    def describe(self) -> dict:
        return {"controller": self.name, "model_family": "gru (inverse)"}
