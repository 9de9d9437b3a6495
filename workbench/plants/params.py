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

# Control rates a simulator runs: below 1 Hz a period holds tens of thousands of fine steps and
# nothing of a piezo stage is left to control; 1 MHz is far above the servo rates of digital
# piezo controllers (tens of kHz), and a 0.1 s block of samples there is already ~5 MB.
RATE_RANGE_HZ = (1.0, 1.0e6)
SIM_RATE_RANGE_HZ = (20_000.0, 1.0e7)  # the fine integration grid (packing.fine_grid)

RULES = {  # name -> (test, what the value must be)
    "finite": (math.isfinite, "a finite number"),
    "positive": (lambda v: math.isfinite(v) and v > 0, "a positive number"),
    "positive or inf": (lambda v: v > 0, "a positive number (inf: no limit)"),
    "nonnegative": (lambda v: math.isfinite(v) and v >= 0, "a number ≥ 0"),
    "fraction": (lambda v: 0 <= v <= 1, "in [0, 1]"),
}


def check_fields(obj, **rules: str) -> None:
    """Refuse the first field of ``obj`` that breaks its rule (`RULES`), naming it and its value.

    `workbench.config.override` prefixes the message with the plant and the field's group, so
    a bad ``--plant-arg`` reads e.g. ``plant p753: mechanics.payload_g=-1.0: must be a number
    ≥ 0``."""
    for name, rule in rules.items():
        value = getattr(obj, name)
        test, text = RULES[rule]
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not test(value):
            raise ConfigError(f"{name}={value!r}: must be {text}")


def check_control_rate(rate_hz: float, default_hz: float) -> None:
    """Refuse a control rate [Hz] a simulator cannot run, naming the range it can.

    Parameters
    ----------
    rate_hz : float
        The control rate asked for, Hz; must lie in `RATE_RANGE_HZ`.
    default_hz : float
        The simulator's default rate, Hz (named in the message).
    """
    lo, hi = RATE_RANGE_HZ
    if not (isinstance(rate_hz, (int, float)) and lo <= rate_hz <= hi):
        raise ConfigError(f"--rate {rate_hz:g} Hz is outside the {lo:g}…{hi:g} Hz a simulator "
                          f"runs at (its default is {default_hz:g} Hz); choose a rate in that "
                          "range")


@dataclass(frozen=True)
class Amplifier:
    """The voltage amplifier: command range and slew limit [V, V/s], then a first- or
    second-order low-pass [Hz] to the stack voltage v_p (per-field comments below)."""

    command_min_v: float
    command_max_v: float
    slew_v_per_s: float  # rate limit of the applied command
    bandwidth_hz: float  # small-signal -3 dB (order 1) or natural frequency (order 2)
    damping: float = 0.0  # ζ of a second-order amplifier; 0 selects a first-order low-pass
    rest_v: float = 0.0  # command at rest (after reset)

    def __post_init__(self) -> None:
        check_fields(self, command_min_v="finite", command_max_v="finite",
                     slew_v_per_s="positive or inf", bandwidth_hz="positive",
                     damping="nonnegative", rest_v="finite")
        if not self.command_min_v < self.command_max_v:
            raise ConfigError(f"command_min_v={self.command_min_v!r} must be below "
                              f"command_max_v={self.command_max_v!r}")
        if not self.command_min_v <= self.rest_v <= self.command_max_v:
            raise ConfigError(f"rest_v={self.rest_v!r}: must lie in the command range "
                              f"{self.command_min_v:g}…{self.command_max_v:g} V")


@dataclass(frozen=True)
class Hysteresis:
    """Bouc–Wen with n = 1: dh = α·d·dv − β|dv|h − γ·dv|h| (h in um, v in V).

    ``alpha`` (α) is dimensionless, ``beta_per_v`` (β) and ``gamma_per_v`` (γ) are in 1/V;
    d is `Mechanics.gain_um_per_v`. ``rest`` is the state the stage rests in: ``virgin``
    (h = 0, never driven) or ``cycled``
    (after full-range cycles ending at the rest command, with the sensor zeroed there — how a
    strain-gauge reader such as the KSG101 is zeroed on a stage that has been exercised). A
    cycled stage's steady loop starts at 0 µm instead of above it.
    """

    alpha: float
    beta_per_v: float
    gamma_per_v: float
    rest: str = "virgin"

    def __post_init__(self) -> None:
        check_fields(self, alpha="finite", beta_per_v="nonnegative", gamma_per_v="finite")
        if self.beta_per_v + self.gamma_per_v < 0:
            # for dv > 0 and h > 0, dh/dv = α·d − (β + γ)·h: with β + γ < 0, h grows
            # exponentially for as long as the command keeps rising
            raise ConfigError(f"gamma_per_v={self.gamma_per_v!r}: β + γ must be ≥ 0 (β = "
                              f"{self.beta_per_v!r}), or the Bouc–Wen state grows without bound")
        if self.rest not in ("virgin", "cycled"):
            raise ConfigError(f"rest={self.rest!r}: must be virgin or cycled")


@dataclass(frozen=True)
class Creep:
    """A chain of first-order stages, one per decade of time constant, each of gain
    ``per_decade``: their sum rises by ≈ ``per_decade`` of the step per decade of time
    (PI's law x(t) = x(0.1 s)·(1 + γ·log10(t / 0.1 s)))."""

    per_decade: float
    tau_min_s: float = 0.1
    tau_max_s: float = 1000.0

    def __post_init__(self) -> None:
        check_fields(self, per_decade="nonnegative", tau_min_s="positive", tau_max_s="positive")
        if self.tau_max_s < self.tau_min_s:
            raise ConfigError(f"tau_max_s={self.tau_max_s!r}: must be ≥ tau_min_s="
                              f"{self.tau_min_s!r}")

    def time_constants(self) -> list[float]:
        """The stages' time constants, s: ``tau_min_s`` × 10^i up to ``tau_max_s`` (none
        when ``per_decade`` is 0)."""
        if self.per_decade == 0.0:
            return []
        decades = round(math.log10(self.tau_max_s / self.tau_min_s))
        return [self.tau_min_s * 10.0**i for i in range(decades + 1)]


@dataclass(frozen=True)
class Mechanics:
    """The stack's static gain [µm/V] and first resonance [Hz, ζ] with its stiffness [N/µm]
    and payload [g] (per-field comments below)."""

    gain_um_per_v: float  # d: quasi-static displacement per volt before hysteresis
    resonance_hz: float  # unloaded first resonance
    damping: float  # ζ unloaded
    stiffness_n_per_um: float  # sets the effective mass, hence the loaded resonance
    payload_g: float = 0.0

    def __post_init__(self) -> None:
        check_fields(self, gain_um_per_v="positive", resonance_hz="positive",
                     damping="nonnegative", stiffness_n_per_um="positive",
                     payload_g="nonnegative")

    def effective_mass_kg(self) -> float:
        """The unloaded effective mass k / ω_n², kg."""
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
    """A displacement sensor: first-order low-pass [Hz], white noise [nm RMS], quantisation
    [nm], sample-and-hold [Hz] and a fixed delay with optional jitter (per-field comments)."""

    noise_nm_rms: float
    lsb_nm: float  # quantisation step; 0 for none
    bandwidth_hz: float  # first-order low-pass before sampling
    rate_hz: float = 0.0  # sample-and-hold rate; 0 samples at every control period
    delay_periods: int = 0  # fixed feedback delay, in sensor periods
    jitter_probability: float = 0.0  # chance a sample arrives one sensor period later still

    def __post_init__(self) -> None:
        check_fields(self, noise_nm_rms="nonnegative", lsb_nm="nonnegative",
                     bandwidth_hz="positive", rate_hz="nonnegative",
                     jitter_probability="fraction")
        if isinstance(self.delay_periods, bool) or not isinstance(self.delay_periods, int) \
                or self.delay_periods < 0:
            raise ConfigError(f"delay_periods={self.delay_periods!r}: must be an integer ≥ 0")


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

    def __post_init__(self) -> None:
        check_fields(self, end_effector_g="positive", normal_force_n="nonnegative",
                     coulomb_mu="nonnegative", static_mu="nonnegative",
                     stribeck_um_per_s="positive", bristle_n_per_um="positive",
                     bristle_damping_n_s_per_m="nonnegative", viscous_n_s_per_m="nonnegative",
                     breakaway_fraction="fraction")
        if self.static_mu < self.coulomb_mu:
            raise ConfigError(f"static_mu={self.static_mu!r}: must be ≥ coulomb_mu="
                              f"{self.coulomb_mu!r} (static friction is the larger)")


@dataclass(frozen=True)
class PEAParams:
    """Every parameter of a `PEASimulator`: its parts, its default control rate [Hz] and the
    least rate of its fine integration grid [Hz] (per-field comments below)."""

    amplifier: Amplifier
    hysteresis: Hysteresis
    creep: Creep
    mechanics: Mechanics
    sensor: Sensor
    rate_hz: float  # default control rate
    sim_rate_hz: float = 40_000.0  # the fine integration grid is at least this fast

    def __post_init__(self) -> None:
        check_fields(self, rate_hz="positive", sim_rate_hz="positive")
        lo, hi = SIM_RATE_RANGE_HZ
        if not lo <= self.sim_rate_hz <= hi:
            raise ConfigError(f"sim_rate_hz={self.sim_rate_hz!r}: the integration grid must "
                              f"be {lo:g}…{hi:g} Hz")
        lo, hi = RATE_RANGE_HZ
        if not lo <= self.rate_hz <= hi:
            raise ConfigError(f"rate_hz={self.rate_hz!r}: the default control rate must be "
                              f"{lo:g}…{hi:g} Hz")


@dataclass(frozen=True)
class StickSlipParams:
    """A `StickSlipSimulator`: the stack and its driving object (``pea``), the LuGre
    contact with the end-effector (``friction``), and the sensor on the end-effector."""

    pea: PEAParams
    friction: Friction
    end_effector_sensor: Sensor
