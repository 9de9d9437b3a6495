"""The measured state a NARMAX model needs to predict from, kept up to date in a loop.

Each control period brings one measurement y(k−1) and (after the controller decides) one
command u(k). The model's state is its creep-free output lags and creep states, inferred from
the measurements exactly as the training and evaluation code does
(`workbench.models.narmax_kernels.creep_states`, inlined here for one sample), plus the
command history its exogenous columns need.
"""

from __future__ import annotations

import numpy as np

from workbench.control.nmpc_kernels import HYSTERETIC, INCREMENT, PAPER
from workbench.errors import ConfigError

FORMS = {"paper": PAPER, "increment": INCREMENT, "hysteretic": HYSTERETIC}


class NarmaxState:
    def __init__(self, model):
        if getattr(model, "family", None) != "narmax":
            raise ConfigError(f"this controller predicts with a NARMAX model (`workbench train "
                              f"narmax`); {getattr(model, 'family', type(model).__name__)!r} "
                              "models are not supported as its predictor")
        self.model = model
        c, s = model.config, model.scales
        (self.H, self.D, self.na, self.A, self.skip, self.eq, static, self.oscale,
         self.ca) = model.kernel_args()
        if self.eq and list(static) != [0, self.na]:
            raise ConfigError(f"unexpected rest columns {list(static)} in this NARMAX model")
        h, d = self.H, self.D
        W1 = model.theta[:h * d].reshape(h, d)
        self.Wh = np.ascontiguousarray(W1[:, :self.na] @ self.A)
        self.form = FORMS[c.form]
        self.nk, self.nb = c.nk, c.nb
        self.theta = np.ascontiguousarray(model.theta)
        self.creep = model.creep_gains.copy()
        self.den = 1.0 + float(np.sum(self.creep * (1.0 - self.ca)))
        self.s = s
        self.hist = np.zeros(self.na)
        self.z = np.zeros(self.ca.size)
        self.upast = np.zeros(c.nk + c.nb + 2)

    def args(self) -> tuple:
        """The model part of the kernels' argument list."""
        s = self.s
        return (self.theta, self.H, self.D, self.na, self.Wh, self.skip, self.eq, self.oscale,
                self.ca, self.form, self.nk, self.nb, s.u_mean, s.u_std, s.du_std)

    def normalise(self, y: float) -> float:
        return (y - self.s.y_mean) / self.s.y_std

    def denormalise(self, yn):
        return yn * self.s.y_std + self.s.y_mean

    def reset(self, measurement: float, command: float) -> None:
        """At rest: every lag equals the rest values, creep settled there."""
        yn = self.normalise(measurement)
        total = 1.0 + float(np.sum(self.creep))
        self.z[:] = yn / total
        self.hist[:] = yn - float(np.dot(self.creep, self.z))
        self.upast[:] = command

    def measured(self, y: float) -> None:
        """Take in y(k−1): invert y = y_nc + Σ c z for this sample and shift the lags."""
        yn = self.normalise(y)
        ync = (yn - float(np.dot(self.creep * self.ca, self.z))) / self.den
        self.z = self.ca * self.z + (1.0 - self.ca) * ync
        if self.na:
            self.hist[1:] = self.hist[:-1]
            self.hist[0] = ync

    def commanded(self, u: float) -> None:
        self.upast[1:] = self.upast[:-1]
        self.upast[0] = u
