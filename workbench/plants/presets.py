"""Simulator presets standing in for the rigs of the four papers.

Each number says where it comes from: the paper (section or table), a datasheet-class figure,
"calibrated" — solved for by ``tools/calibrate_presets.py`` (Bouc–Wen α for the loop width of a
1 Hz full-range sine, static gain d for its travel; the physics tests re-measure both) — or
"assumed" where no source gives it.
"""

from __future__ import annotations

from dataclasses import dataclass

from workbench.plants.params import (Amplifier, Creep, Friction, Hysteresis, Mechanics,
                                     PEAParams, Sensor, StickSlipParams)


@dataclass(frozen=True)
class Preset:
    """A simulator preset: its ``name`` (``p753``), a one-line ``summary``, its ``params``
    and ``sources``, which says for each parameter (by dotted path) where its number comes
    from."""

    name: str
    summary: str
    params: PEAParams | StickSlipParams
    sources: dict[str, str]


# PI P-753.1CD on an E-505-class amplifier, capacitive sensor read by a 16-bit DAQ (001_…).
P753 = PEAParams(
    amplifier=Amplifier(
        command_min_v=-20.0, command_max_v=120.0,
        slew_v_per_s=2.0e5,
        bandwidth_hz=1300.0, damping=0.0),
    hysteresis=Hysteresis(alpha=0.3009, beta_per_v=0.01, gamma_per_v=0.01),
    creep=Creep(per_decade=0.015),
    mechanics=Mechanics(gain_um_per_v=0.12987, resonance_hz=5600.0, damping=0.08,
                        stiffness_n_per_um=45.0),
    sensor=Sensor(noise_nm_rms=0.5, lsb_nm=0.46, bandwidth_hz=10_000.0),
    rate_hz=10_000.0, sim_rate_hz=40_000.0)

P753_SOURCES = {
    "amplifier.command_*_v": "issue/PI E-505 range −20…120 V (the TIE paper itself drives −10…90 V)",
    "amplifier.slew_v_per_s": "E-505-class ~0.3 A into the stack's ~1.5 µF: ≈ 0.2 V/µs",
    "amplifier.bandwidth_hz, damping": "first order at 1.3 kHz, so that command -> measured displacement is -3 dB at 1.5 kHz, the small-signal bandwidth of the "
    "TIE paper's identified G(z) = (0.4931z − 0.2931)/(z² − 1.504z + 0.7041) at 0.05 ms "
    "(poles ≈ 1.46 kHz). G's ≈2x peak is not reproduced: an underdamped amplifier driven by a "
    "ZOH DAC rings at every step and dithers the hysteresis, making the loop depend on the "
    "control rate (measured: 12 % → 13 % at 2 kHz)",
    "hysteresis": "calibrated: 12 % loop width (max branch gap / travel) of a 1 Hz full-range sine; "
    "PI quotes 10–15 % open-loop hysteresis",
    "creep.per_decade": "PI creep law, 1–2 % of the step per decade of time",
    "mechanics.gain_um_per_v": "calibrated: 15 µm peak-to-peak for a 1 Hz −20…120 V sine (TIE §IV: "
    "'up to 15 µm')",
    "mechanics.resonance_hz": "P-753 datasheet: 5.6 kHz unloaded",
    "mechanics.stiffness_n_per_um": "P-753-class datasheet order (45 N/µm); sets the effective "
    "mass (≈36 g), so a payload lowers the resonance as √(m₀/(m₀+m))",
    "mechanics.damping": "assumed (lightly damped flexure stage)",
    "sensor.noise_nm_rms": "issue: ~0.5 nm RMS (the TIE paper reports ~2 nm peak noise amplitude)",
    "sensor.lsb_nm": "16-bit PCI-1716 over ±10 V with 15 µm ≈ 10 V: 0.46 nm",
    "sensor.bandwidth_hz": "assumed capacitive-sensor electronics bandwidth",
    "rate_hz": "10 kHz default control rate; the TIE paper samples at 0.05 ms (use --rate 20000)",
}

# Thorlabs PK4FYC2 stack, KPZ101 driver, strain gauges via AMP002 + KSG101 (003_…, Table 1).
PK4FYC2 = PEAParams(
    amplifier=Amplifier(command_min_v=0.0, command_max_v=150.0, slew_v_per_s=1.0e4,
                        bandwidth_hz=1000.0, damping=0.0),
    hysteresis=Hysteresis(alpha=0.4103, beta_per_v=0.006, gamma_per_v=0.006, rest="cycled"),
    creep=Creep(per_decade=0.01),
    mechanics=Mechanics(gain_um_per_v=0.36752, resonance_hz=34_000.0, damping=0.1,
                        stiffness_n_per_um=10.0),
    sensor=Sensor(noise_nm_rms=9.0, lsb_nm=1.2, bandwidth_hz=5000.0),
    rate_hz=1000.0, sim_rate_hz=40_000.0)

PK4FYC2_SOURCES = {
    "amplifier.command_*_v": "003_… §2: 0–150 V",
    "amplifier.bandwidth_hz": "003_… Table 1: KPZ101 maximum output bandwidth 1 kHz (first order)",
    "amplifier.slew_v_per_s": "assumed, high enough for the paper's 10 Hz tests",
    "hysteresis": "calibrated: 14 % loop width; 003_… quotes a 15 % maximum error, mostly "
    "hysteresis",
    "hysteresis.rest": "cycled: the KSG101 gauge reader is zeroed on an exercised stage, so the "
    "steady 0–150 V loop runs from 0 to its 38.5 µm travel (a virgin rest would put it 8 µm up)",
    "creep.per_decade": "assumed 1 % per decade (strain-gauge stacks creep less in closed loop; "
    "open-loop value from the PI law's low end)",
    "mechanics.gain_um_per_v": "calibrated: 38.5 µm at 150 V (003_… Table 1)",
    "mechanics.resonance_hz": "003_… Table 1: 34 kHz",
    "mechanics.stiffness_n_per_um, damping": "assumed",
    "sensor.noise_nm_rms": "issue: ~9 nm RMS gauge noise",
    "sensor.lsb_nm": "KSG101 0–10 V into a 16-bit DS1104 ADC: ≈1.2 nm (the paper: 1 nm resolution)",
    "sensor.bandwidth_hz": "assumed",
    "rate_hz": "003_… §2: control at 1 kHz (training data at 0.1 ms: use --rate 10000)",
}

# The Thorlabs stack of 000_…: 0–60 V driver, self-sensing feedback at ~250 Hz over COM ports.
SELFSENSING250 = PEAParams(
    amplifier=Amplifier(command_min_v=0.0, command_max_v=60.0, slew_v_per_s=1.0e4,
                        bandwidth_hz=2000.0, damping=0.0),
    hysteresis=Hysteresis(alpha=0.3154, beta_per_v=0.02, gamma_per_v=0.02),
    creep=Creep(per_decade=0.015),
    mechanics=Mechanics(gain_um_per_v=0.25021, resonance_hz=40_000.0, damping=0.1,
                        stiffness_n_per_um=20.0),
    sensor=Sensor(noise_nm_rms=3.0, lsb_nm=1.0, bandwidth_hz=1000.0, rate_hz=250.0,
                  delay_periods=1, jitter_probability=0.15),
    rate_hz=250.0, sim_rate_hz=20_000.0)

SELFSENSING250_SOURCES = {
    "amplifier.command_*_v": "000_… §Experiment setup: 0–60 V driver",
    "amplifier.bandwidth_hz, slew": "assumed ('the driver has higher maximal output rate')",
    "hysteresis": "calibrated: 12 % loop width",
    "mechanics.gain_um_per_v": "calibrated: 12 µm at 60 V (the paper gives no travel; its "
    "references are a few µm)",
    "mechanics.resonance_hz, stiffness, damping": "assumed (small stack, far above 250 Hz)",
    "sensor.rate_hz": "000_…: 'the sampling rate of the sensor is about 250 Hz'",
    "sensor.delay_periods, jitter_probability": "000_…: feedback 'usually' one period late, "
    "sometimes two (15 % of samples assumed)",
    "sensor.noise_nm_rms, lsb_nm": "assumed from Table 1's nm-level PID errors",
    "rate_hz": "250 Hz: 500 points per 0.5 Hz period (000_… §Verification)",
}

# Stick–slip device of 004_…: a 12 µm P-753.1CD driving object, end-effector on V-grooves.
PASSD = StickSlipParams(
    pea=PEAParams(
        amplifier=P753.amplifier,
        hysteresis=P753.hysteresis,
        creep=P753.creep,
        mechanics=Mechanics(gain_um_per_v=0.10389, resonance_hz=5600.0, damping=0.08,
                            stiffness_n_per_um=45.0, payload_g=5.0),
        sensor=Sensor(noise_nm_rms=0.5, lsb_nm=0.05, bandwidth_hz=10_000.0),
        rate_hz=1000.0, sim_rate_hz=50_000.0),
    friction=Friction(end_effector_g=20.0, normal_force_n=0.196, coulomb_mu=0.2, static_mu=0.25,
                      stribeck_um_per_s=100.0, bristle_n_per_um=1.0,
                      bristle_damping_n_s_per_m=140.0, viscous_n_s_per_m=0.4),
    end_effector_sensor=Sensor(noise_nm_rms=3.0, lsb_nm=10.0, bandwidth_hz=2000.0))

PASSD_SOURCES = {
    "pea.mechanics.gain_um_per_v": "calibrated: 12 µm stroke (004_… §IV: 'up to 12 µm')",
    "pea.mechanics.payload_g": "assumed 5 g driving object with its silicon wafer",
    "pea.sensor.lsb_nm": "004_…: built-in capacitive sensor, 0.05 nm resolution",
    "pea.rate_hz": "004_…: sampling interval 0.001 s",
    "friction.end_effector_g, normal_force_n": "assumed 20 g end-effector resting on the grooves "
    "(normal force = its weight)",
    "friction.*_mu": "assumed, polished silicon on silicon",
    "friction.bristle_*": "assumed LuGre bristle stiffness/damping (sub-nm presliding at the "
    "sub-step phase's accelerations)",
    "end_effector_sensor.lsb_nm": "004_…: Kaman SMT 9700 inductive sensor, 0.01 µm resolution",
    "end_effector_sensor.noise_nm_rms, bandwidth_hz": "assumed",
    "others": "as p753",
}

PRESETS: dict[str, Preset] = {
    "p753": Preset("p753", "PI P-753.1CD-class stack, capacitive sensor (001_…, TIE)", P753,
                   P753_SOURCES),
    "pk4fyc2": Preset("pk4fyc2", "Thorlabs PK4FYC2 + KPZ101 + KSG101 strain gauges (003_…)",
                      PK4FYC2, PK4FYC2_SOURCES),
    "selfsensing250": Preset("selfsensing250", "Thorlabs stack, 0–60 V, self-sensing feedback at "
                             "250 Hz, one period late, sometimes two (000_…)", SELFSENSING250,
                             SELFSENSING250_SOURCES),
    "passd": Preset("passd", "stick–slip positioner: 12 µm P-753 stack + LuGre end-effector "
                    "(004_…)", PASSD, PASSD_SOURCES),
}
