"""The delayed-feedback EKF of `000_…` (eq. 20–29) in the multi-step NMPC, checked step for
step against a reference built on filterpy's ``ExtendedKalmanFilter``.

What is compared: the controller's recursion (`MultistepNmpc._fuse`, plain Python fed by the
numba kernel `forward`, which gives the prediction ŷ⁻ and its Jacobian g) and filterpy's EKF
with the same process model — x⁻ = ŷ⁻ (the network's prediction through the applied command),
F = g, Q = c_Q, H = 1 — and the adaptive R of eq. 27–29 computed here from the logged
predictions and readings, independently of the controller's buffers. filterpy updates P in
Joseph form, (1 − KH)P⁻(1 − KH)ᵀ + KRKᵀ; the paper's (1 − K)P⁻ (eq. 24) is the same number
for the optimal gain, so they agree to rounding. The bound on stale runs (not in the paper:
after ``max_stale`` periods in a row with R's stale term above P⁻, the reading is fused as
fresh) is counted here from filterpy's own P⁻.
"""

import dataclasses
import math
from collections import deque

import numpy as np
import pytest
from filterpy.kalman import ExtendedKalmanFilter

from workbench.control.base import Limits
from workbench.control.multistep import MultistepConfig, MultistepNmpc
from workbench.models.lagged import LaggedModel, multistep_config


class _NetworkEkf(ExtendedKalmanFilter):
    """filterpy's EKF whose state prediction is the network's ŷ⁻ (set before ``predict``)."""

    prediction = 0.0

    def predict_x(self, u=0):
        self.x = np.array([[self.prediction]])


class DelayEkfReference:
    """`000_…` eq. 20–29 with filterpy: one scalar state, the displacement the reading lags."""

    def __init__(self, config: MultistepConfig, y0_um: float, horizon: int):
        if config.c_r1 is None:  # R of a fresh reading: the reading's variance, as the NMPC
            config = dataclasses.replace(config, c_r1=config.sigma ** 2)
        c = self.config = config
        self.ekf = _NetworkEkf(dim_x=1, dim_z=1)
        self.ekf.x = np.array([[y0_um]])
        self.ekf.P = np.array([[c.c_q]])
        self.ekf.Q = np.array([[c.c_q]])
        self.ratios = deque([0.0] * c.n_r, maxlen=c.n_r)
        self.ys_prev = y0_um
        self.max_stale = c.max_stale if c.max_stale is not None else horizon
        self.on_model, self.bounded = 0, 0

    def noise(self, ys_um: float, prediction_um: float) -> float:
        """Adaptive R (eq. 27–29) [um²]: the ratio of the move the model predicts to the move
        the reading shows (a stale reading does not move), over the last n_r periods."""
        c = self.config
        moved = prediction_um - self.ys_prev
        self.ratios.append(moved**2 / ((ys_um - self.ys_prev) ** 2 + 2 * c.sigma**2))  # eq. 27
        self.ys_prev = ys_um
        return c.c_r1 + c.c_r2 / (1.0 + math.exp(-min(c.a * (max(self.ratios) - c.b_s), 700)))

    def step(self, ys_um: float, prediction_um: float, g: float):
        """Fuse one reading; returns (estimate [um], gain K, P [um²], R [um²])."""
        R = self.noise(ys_um, prediction_um)
        self.ekf.prediction = prediction_um
        self.ekf.F = np.array([[g]])
        self.ekf.predict()                                                        # eq. 20–22
        self.on_model = self.on_model + 1 if R - self.config.c_r1 > self.ekf.P[0, 0] else 0
        if self.on_model > self.max_stale:
            R, self.on_model, self.bounded = self.config.c_r1, 0, self.bounded + 1
            self.ratios.extend([0.0] * self.config.n_r)
        self.ekf.update(np.array([[ys_um]]), HJacobian=lambda x: np.eye(1), Hx=lambda x: x,
                        R=np.array([[R]]))                                        # eq. 23–26
        return float(self.ekf.x[0, 0]), float(self.ekf.K[0, 0]), float(self.ekf.P[0, 0]), R


def _controller(seed: int = 4) -> MultistepNmpc:
    """A multi-step NMPC on a random (untrained) 3-step network: the EKF sees whatever ŷ⁻ and
    g the network gives, so the network need not be good."""
    cfg = multistep_config(na=3, nb=2, horizon=3, nk=0, hidden=6)
    rng = np.random.default_rng(seed)
    d, h = len(cfg.terms), cfg.hidden
    model = LaggedModel(cfg, np.full(d, 5.0), np.full(d, 3.0), np.full(3, 0.05),
                        rng.normal(0, 0.5, (h, d)), rng.normal(0, 0.1, h),
                        rng.normal(0, 0.5, (3, h)), np.zeros(3), 250.0)
    return MultistepNmpc(model, Limits(0.0, 10.0), MultistepConfig())


def _run(steps: int = 400, delay: int = 3):
    """Close the loop on a first-order stage whose reading lags ``delay`` periods; record what
    the controller's EKF saw (y_s, ŷ⁻, g) and what it made of it (ŷ, K, P, R)."""
    ctl = _controller()
    ctl.reset(measurement=0.0, command=0.0)
    y, readings, commands, seen, made = 0.0, deque([0.0] * (delay + 1)), [0.0, 0.0], [], []
    for k in range(steps):
        ys = readings[0]
        seen.append((ys, ctl.pred, ctl.g))
        r = 4.0 + 3.0 * math.sin(2 * math.pi * k / 80)
        u = ctl.step(reference=np.array([r, 4.0 + 3.0 * math.sin(2 * math.pi * (k + 1) / 80)]),
                     measurement=ys)
        it = ctl.internals
        made.append((it["fused"], it["gain"], ctl.P, it["r_noise"]))
        commands.append(u)
        y = 0.9 * y + 0.1 * 0.8 * u  # 0.8 um/V static gain
        readings.append(y)
        readings.popleft()
    return np.array(seen), np.array(made)


def test_the_controllers_ekf_matches_filterpys_step_for_step():
    seen, made = _run()
    ref = DelayEkfReference(MultistepConfig(), 0.0, horizon=3)
    expected = np.array([ref.step(*row) for row in seen])
    np.testing.assert_allclose(made, expected, rtol=1e-9, atol=1e-12)
    gains = made[:, 1]
    # the run exercised both regimes: a stale reading (large R, small K) and a fresh one,
    # and the bound on a stale run
    assert gains.min() < 0.05 and gains.max() > 0.5 and ref.bounded > 0
    assert np.ptp(made[:, 3]) > 0.5  # R adapted (c_R2 = 1 um² of range)


def test_the_comparison_sees_a_wrong_filter():
    """A reference with another process noise, or without the bound on stale runs,
    disagrees: the test above can fail."""
    seen, made = _run()
    for wrong in (MultistepConfig(c_q=2e-3), MultistepConfig(max_stale=10**6)):
        ref = DelayEkfReference(wrong, 0.0, horizon=3)
        expected = np.array([ref.step(*row) for row in seen])
        with pytest.raises(AssertionError):
            np.testing.assert_allclose(made, expected, rtol=1e-9, atol=1e-12)
