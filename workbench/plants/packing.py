"""Turn physical parameters into the flat coefficient arrays the kernels read.

Everything that depends only on parameters and the fine time step (matrix exponentials, filter
coefficients, slew per period) is computed here once, so the kernels do only arithmetic.
"""

from __future__ import annotations

import math

import numpy as np

from workbench.errors import ConfigError
import workbench.plants.kernels as K
from workbench.plants.params import Amplifier, Friction, PEAParams, Sensor


def fine_grid(params: PEAParams, period_s: float) -> tuple[int, float]:
    """(substeps per control period, fine step [s]); the fine rate is ≥ ``sim_rate_hz``.

    Parameters
    ----------
    params : PEAParams
        Its ``sim_rate_hz`` (Hz) bounds the fine step.
    period_s : float
        The control period, s.

    Returns
    -------
    n_sub : int
        Fine steps per control period, ≥ 1.
    dt : float
        The fine step, s (``period_s / n_sub``).
    """
    if params.sim_rate_hz < 20_000:
        raise ConfigError(f"sim_rate_hz={params.sim_rate_hz}: the integration grid must be "
                          "at least 20 kHz")
    n_sub = max(1, math.ceil(params.sim_rate_hz * period_s - 1e-9))
    return n_sub, period_s / n_sub


def amplifier_matrices(amp: Amplifier, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """The amplifier's zero-order-hold step over ``dt`` [s] on the state [v, v']:
    Φ (2, 2) and Γ (2,) (`kernels.zoh_second_order`, or `kernels.zoh_first_order` when
    ``damping`` is 0)."""
    if amp.damping > 0.0:
        return K.zoh_second_order(2 * math.pi * amp.bandwidth_hz, amp.damping, dt)
    return K.zoh_first_order(amp.bandwidth_hz, dt)


def pack_pea(params: PEAParams, period_s: float) -> np.ndarray:
    """The flat parameter array a PEA kernel reads.

    Parameters
    ----------
    params : PEAParams
        The physics.
    period_s : float
        The control period, s (sets the fine grid, `fine_grid`, and the slew per period).

    Returns
    -------
    ndarray, shape (kernels.PEA_P + kernels.SENSOR_P,)
        Addressed by the ``P_*`` offsets of `workbench.plants.kernels`, then the sensor's
        ``SP_*`` block (`pack_sensor`); values in the kernels' units (V, V per period for
        the slew, µm/V, µm/N).
    """
    n_sub, dt = fine_grid(params, period_s)
    amp, hys, mech = params.amplifier, params.hysteresis, params.mechanics
    if not amp.command_min_v < amp.command_max_v:
        raise ConfigError(f"amplifier range {amp.command_min_v}…{amp.command_max_v} V is empty")
    taus = params.creep.time_constants()
    if len(taus) > K.MAX_CREEP:
        raise ConfigError(f"creep spans {len(taus)} decades; at most {K.MAX_CREEP} are modelled")
    P = np.zeros(K.PEA_P + K.SENSOR_P)
    P[K.P_UMIN], P[K.P_UMAX] = amp.command_min_v, amp.command_max_v
    P[K.P_SLEW] = amp.slew_v_per_s * period_s if math.isfinite(amp.slew_v_per_s) else 1e300
    P[K.P_NSUB] = n_sub
    phi, gamma = amplifier_matrices(amp, dt)
    P[K.P_A00:K.P_A11 + 1] = phi.ravel()
    P[K.P_AG0:K.P_AG1 + 1] = gamma
    P[K.P_ALPHAD] = hys.alpha * mech.gain_um_per_v
    P[K.P_BETA], P[K.P_GAMMA], P[K.P_D] = hys.beta_per_v, hys.gamma_per_v, mech.gain_um_per_v
    P[K.P_H0] = cycled_rest_h(params) if hys.rest == "cycled" else 0.0
    f_loaded, zeta_loaded = mech.loaded()
    phi, gamma, ramp = K.foh_second_order(2 * math.pi * f_loaded, zeta_loaded, dt)
    P[K.P_M00:K.P_M11 + 1] = phi.ravel()
    P[K.P_MG0:K.P_MG1 + 1] = gamma
    P[K.P_MR0:K.P_MR1 + 1] = ramp
    P[K.P_KINV] = 1.0 / mech.stiffness_n_per_um
    P[K.P_NC] = len(taus)
    for i, tau in enumerate(taus):
        P[K.P_CA + i] = -math.expm1(-dt / tau)
        P[K.P_CG + i] = params.creep.per_decade
    P[K.PEA_P:] = pack_sensor(params.sensor, dt, n_sub, what="sensor")
    return P


def cycled_rest_h(params: PEAParams, cycles: int = 4, steps: int = 4000) -> float:
    """The Bouc–Wen state at rest after ``cycles`` quasi-static full-range cycles
    rest → max → min → rest (the kernel's exact step, in volts)."""
    amp, hys, d = params.amplifier, params.hysteresis, params.mechanics.gain_um_per_v
    legs = [(amp.rest_v, amp.command_max_v), (amp.command_max_v, amp.command_min_v),
            (amp.command_min_v, amp.rest_v)]
    h = 0.0
    for _ in range(cycles):
        for a, b in legs:
            if a == b:
                continue
            dv = (b - a) / steps
            for _ in range(steps):
                c = hys.beta_per_v * (1.0 if dv > 0 else -1.0) + \
                    hys.gamma_per_v * (1.0 if h >= 0 else -1.0)
                gain = dv if abs(c * dv) < 1e-12 else -math.expm1(-c * dv) / c
                h += (hys.alpha * d - c * h) * gain
    return h


def pack_sensor(sensor: Sensor, dt: float, n_sub: int, *, what: str) -> np.ndarray:
    """Sensor coefficients; its sample instants fall on the fine grid."""
    if sensor.rate_hz > 0:
        every = max(1, round(1.0 / (sensor.rate_hz * dt)))
    else:
        every = n_sub
    if sensor.delay_periods < 0 or not 0.0 <= sensor.jitter_probability <= 1.0:
        raise ConfigError(f"{what}: delay_periods must be ≥ 0 and jitter_probability in [0, 1]")
    if sensor.delay_periods + 2 > K.QUEUE:
        raise ConfigError(f"{what}: delay_periods={sensor.delay_periods} exceeds the "
                          f"{K.QUEUE - 2} sensor periods the model can hold in flight")
    out = np.zeros(K.SENSOR_P)
    out[K.SP_A], out[K.SP_R] = K.foh_first_order(sensor.bandwidth_hz, dt)
    out[K.SP_SIGMA] = sensor.noise_nm_rms * 1e-3
    out[K.SP_LSB] = sensor.lsb_nm * 1e-3
    out[K.SP_EVERY] = every
    out[K.SP_DELAY] = sensor.delay_periods
    out[K.SP_JITTER] = sensor.jitter_probability
    return out


def pack_friction(friction: Friction, dt: float) -> np.ndarray:
    """The LuGre friction block for the fine step ``dt`` [s], shape (kernels.FRICTION_P,),
    addressed by the ``FP_*`` offsets, in SI units: 1/m_ee [1/kg], F_c and F_s [N], v_s
    [m/s], σ0 [N/m], σ1 and σ2 [N·s/m], dt [s], the breakaway deflection z_ba [m]."""
    out = np.zeros(K.FRICTION_P)
    out[K.FP_INV_M] = 1.0 / (friction.end_effector_g * 1e-3)
    out[K.FP_FC] = friction.coulomb_mu * friction.normal_force_n
    out[K.FP_FS] = friction.static_mu * friction.normal_force_n
    out[K.FP_VS] = friction.stribeck_um_per_s * 1e-6
    out[K.FP_S0] = friction.bristle_n_per_um * 1e6
    out[K.FP_S1] = friction.bristle_damping_n_s_per_m
    out[K.FP_S2] = friction.viscous_n_s_per_m
    out[K.FP_DT] = dt
    out[K.FP_ZBA] = friction.breakaway_fraction * out[K.FP_FC] / out[K.FP_S0]
    return out


def quantise(value: float, lsb_um: float) -> float:
    """The kernels' quantiser, for the first sample taken at reset.

    Parameters
    ----------
    value : float
        A displacement, µm.
    lsb_um : float
        The quantisation step, µm; 0 leaves ``value`` as it is.
    """
    return math.floor(value / lsb_um + 0.5) * lsb_um if lsb_um > 0.0 else value
