"""Physical parameters of the simulated actuators, grouped the way the hardware is.

Signal path of `PEASimulator` (docs/plants.md has the equations):

    command -> clip, slew limit -> amplifier (low-pass) -> v_p (voltage on the stack)
    v_p -> Bouc–Wen hysteresis h -> x_s = d·v_p − h -> creep chain -> x_in
    x_in -> mechanical resonance (ω_n, ζ; payload lowers ω_n) -> x (true displacement)
    x -> sensor low-pass -> noise -> quantisation -> sample-and-hold -> delay -> measurement
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from workbench.errors import ConfigError


@dataclass(frozen=True)
class Amplifier:
    command_min_v: float
    command_max_v: float
    slew_v_per_s: float  # rate limit of the applied command
    bandwidth_hz: float  # small-signal -3 dB (order 1) or natural frequency (order 2)
    damping: float = 0.0  # ζ of a second-order amplifier; 0 selects a first-order low-pass
    rest_v: float = 0.0  # command at rest (after reset)


@dataclass(frozen=True)
class Hysteresis:
    """Bouc–Wen with n = 1: dh = α·d·dv − β|dv|h − γ·dv|h| (h in um, v in V).

    ``rest`` is the state the stage rests in: ``virgin`` (h = 0, never driven) or ``cycled``
    (after full-range cycles ending at the rest command, with the sensor zeroed there — how a
    strain-gauge reader such as the KSG101 is zeroed on a stage that has been exercised). A
    cycled stage's steady loop starts at 0 µm instead of above it.
    """

    alpha: float
    beta_per_v: float
    gamma_per_v: float
    rest: str = "virgin"

    def __post_init__(self) -> None:
        if self.rest not in ("virgin", "cycled"):
            raise ConfigError(f"hysteresis.rest must be virgin or cycled, got {self.rest!r}")


@dataclass(frozen=True)
class Creep:
    """A chain of first-order stages, one per decade of time constant, each of gain
    ``per_decade``: their sum rises by ≈ ``per_decade`` of the step per decade of time
    (PI's law x(t) = x(0.1 s)·(1 + γ·log10(t / 0.1 s)))."""

    per_decade: float
    tau_min_s: float = 0.1
    tau_max_s: float = 1000.0

    def time_constants(self) -> list[float]:
        if self.per_decade == 0.0:
            return []
        decades = round(math.log10(self.tau_max_s / self.tau_min_s))
        return [self.tau_min_s * 10.0**i for i in range(decades + 1)]


@dataclass(frozen=True)
class Mechanics:
    gain_um_per_v: float  # d: quasi-static displacement per volt before hysteresis
    resonance_hz: float  # unloaded first resonance
    damping: float  # ζ unloaded
    stiffness_n_per_um: float  # sets the effective mass, hence the loaded resonance
    payload_g: float = 0.0

    def effective_mass_kg(self) -> float:
        omega = 2 * math.pi * self.resonance_hz
        return self.stiffness_n_per_um * 1e6 / omega**2

    def loaded(self) -> tuple[float, float]:
        """(resonance_hz, damping) with the payload: same stiffness and damping coefficient."""
        m0 = self.effective_mass_kg()
        m = m0 + self.payload_g * 1e-3
        ratio = math.sqrt(m0 / m)
        return self.resonance_hz * ratio, self.damping * ratio


@dataclass(frozen=True)
class Sensor:
    noise_nm_rms: float
    lsb_nm: float  # quantisation step; 0 for none
    bandwidth_hz: float  # first-order low-pass before sampling
    rate_hz: float = 0.0  # sample-and-hold rate; 0 samples at every control period
    delay_periods: int = 0  # fixed feedback delay, in sensor periods
    jitter_probability: float = 0.0  # chance a sample arrives one sensor period later still


@dataclass(frozen=True)
class Friction:
    """Elasto-plastic LuGre contact between the driving object and the end-effector."""

    end_effector_g: float
    normal_force_n: float
    coulomb_mu: float
    static_mu: float
    stribeck_um_per_s: float
    bristle_n_per_um: float  # σ0
    bristle_damping_n_s_per_m: float  # σ1
    viscous_n_s_per_m: float  # σ2
    breakaway_fraction: float = 0.7  # purely elastic stick below this share of F_c/σ0


@dataclass(frozen=True)
class PEAParams:
    amplifier: Amplifier
    hysteresis: Hysteresis
    creep: Creep
    mechanics: Mechanics
    sensor: Sensor
    rate_hz: float  # default control rate
    sim_rate_hz: float = 40_000.0  # the fine integration grid is at least this fast


@dataclass(frozen=True)
class StickSlipParams:
    pea: PEAParams
    friction: Friction
    end_effector_sensor: Sensor
