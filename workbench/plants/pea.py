"""Simulated piezoelectric stack actuator (`PEASimulator`) and the machinery it shares with
the stick–slip simulator: a fine integration grid under a fixed control period, seeded noise,
and ``step`` / ``simulate`` through one numba kernel."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from workbench.config import to_dict
import workbench.plants.kernels as K
from workbench.plants.packing import fine_grid, pack_pea, quantise
from workbench.plants.params import PEAParams, check_control_rate
from workbench.plants.protocol import (Block, PlantBase, PlantInfo, Sample, check_command,
                                       check_commands, period_ns)
from workbench.plants.randomness import RandomStreams
from workbench.signals import (COMMAND, DISPLACEMENT, PIEZO_VOLTAGE, T_NS, TRUE_DISPLACEMENT,
                               Channel)

CHUNK = 65536  # commands per kernel call in simulate(); bounds the noise buffers


class KernelPlant(PlantBase):
    """Base of the simulators: subclasses set ``_P``, ``_S0``, the output channels and
    ``_run``; this class owns time, randomness and the Plant protocol methods."""

    info: PlantInfo
    _channels: tuple[Channel, ...]  # output columns after command and displacement
    _sensors: int  # noise draws per sensor sample instant
    _P: np.ndarray
    _S0: np.ndarray

    def _setup(self, params: PEAParams, rate_hz: float | None) -> None:
        if rate_hz is not None:
            check_control_rate(rate_hz, params.rate_hz)
        self._period_ns = period_ns(rate_hz if rate_hz is not None else params.rate_hz)
        self._n_sub, self._dt = fine_grid(params, self._period_ns * 1e-9)
        self._cmd = np.zeros(1)
        self._out1 = np.zeros((1, 2 + len(self._channels)))
        self._state_names = [c.name for c in self._channels]

    def _run(self, commands: np.ndarray, out: np.ndarray) -> None:
        raise NotImplementedError

    # -- Plant protocol -------------------------------------------------------------------
    def reset(self, seed: int | None = None) -> Sample:
        self._rand = RandomStreams(seed)
        self._S = self._S0.copy()
        self._k = 0
        self._rand.reserve(self._sensors, 0)
        for sensor_p, sensor_s in self._sensor_offsets():
            sigma, lsb = self._P[sensor_p + K.SP_SIGMA], self._P[sensor_p + K.SP_LSB]
            noise = self._rand.normal[self._rand.cursor[0]]
            self._rand.cursor[0] += 1
            self._S[sensor_s + K.SS_MEAS] = quantise(self._S[sensor_s + K.SS_FILT]
                                                     + sigma * noise, lsb)
        return self._sample(0, self._initial_row())

    def step(self, command_v: float) -> Sample:
        self._cmd[0] = check_command(command_v)
        self._rand.reserve(self._sensors * self._n_sub, self._sensors * self._n_sub)
        self._run(self._cmd, self._out1)
        self._k += 1
        return self._sample(self._k * self._period_ns, self._out1[0].tolist())

    def simulate(self, commands_v: np.ndarray) -> Block:
        commands = check_commands(commands_v)
        n = commands.shape[0]
        out = np.empty((n, 2 + len(self._channels)))
        for start in range(0, n, CHUNK):
            stop = min(n, start + CHUNK)
            need = self._sensors * self._n_sub * (stop - start)
            self._rand.reserve(need, need)
            self._run(commands[start:stop], out[start:stop])
        block: Block = {T_NS.name: (self._k + 1 + np.arange(n, dtype=np.int64)) * self._period_ns}
        for i, channel in enumerate((COMMAND, DISPLACEMENT, *self._channels)):
            block[channel.name] = out[:, i]
        self._k += n
        return block

    # -- helpers --------------------------------------------------------------------------
    def _sample(self, t_ns: int, row: list[float]) -> Sample:
        return Sample(t_ns, row[0], row[1], dict(zip(self._state_names, row[2:])))

    def _sensor_offsets(self) -> list[tuple[int, int]]:
        return [(K.PEA_P, K.PEA_S)]

    def _initial_row(self) -> list[float]:
        S = self._S
        return [S[K.S_UPREV], S[K.PEA_S + K.SS_MEAS], S[K.S_X], S[K.S_VA]]

    def _info(self, kind: str, name: str, params, pea: PEAParams) -> PlantInfo:
        amp = pea.amplifier
        latency = sensor_latency_s(pea, self._period_ns * 1e-9)
        parameters = self._parameters(params, pea)
        parameters["derived"]["reading_latency_s"] = latency
        return PlantInfo(
            kind=kind, name=name, rate_hz=1e9 / self._period_ns,
            command_min_v=amp.command_min_v, command_max_v=amp.command_max_v,
            slew_v_per_s=amp.slew_v_per_s, rest_v=amp.rest_v, simulated=True,
            channels=self._channels, parameters=parameters, latency_s=latency,
            latencies_s=self._latencies(params))

    def _latencies(self, params) -> dict[str, float]:
        """Latencies of measured channels other than the displacement (none here)."""
        return {}

    def _parameters(self, params, pea: PEAParams) -> dict:
        """Everything that rebuilds this plant, plus the grid and loaded figures it implies."""
        f_loaded, zeta_loaded = pea.mechanics.loaded()
        fine_hz = 1.0 / self._dt
        return {
            **to_dict(params),
            "derived": {
                "fine_rate_hz": fine_hz, "substeps": self._n_sub,
                "sensor_rate_hz": float(fine_hz / self._P[K.PEA_P + K.SP_EVERY]),
                "loaded_resonance_hz": f_loaded, "loaded_damping": zeta_loaded,
                "effective_mass_g": pea.mechanics.effective_mass_kg() * 1e3,
            },
        }


def sensor_latency_s(params: PEAParams, period_s: float) -> float:
    """How long before a control instant the displacement reading measured the stage, on
    average [s] — the latency `PlantInfo.latency_s` declares.

    What a sensor's low-pass costs depends on how the stage moves across the sample instant:
    a stage that settles within each period under the held command (`pk4fyc2` at 1 kHz: a
    1 kHz amplifier, 1 ms periods) is nearly still there and its 5 kHz sensor lags it by
    0.5 µs, not 1/(2π·5 kHz) = 32 µs; one that is still moving (`p753` at 10 kHz) shows most
    of the group delay. So the filter's and the delay's share is measured on the plant's own
    kernel, noise, hysteresis and creep off: for a small command step, the area between the
    sampled true and measured step responses over the final value, times the period — the
    difference of the two responses' mean delays (the DC group delay). To it are added the
    sample-and-hold's mean age at the control instants (the sensor samples every ``every``
    fine steps and the controller reads at every ``n_sub``-th: the held sample's age cycles
    through the multiples of g = gcd(every, n_sub) below ``every``, mean (every − g)/2 steps)
    and the jitter's extra sensor period times its probability."""
    n_sub, dt = fine_grid(params, period_s)
    sensor = params.sensor
    every = max(1, round(1.0 / (sensor.rate_hz * dt))) if sensor.rate_hz > 0 else n_sub
    hold = (every - math.gcd(every, n_sub)) / 2 * dt
    jitter = sensor.jitter_probability * every * dt
    quiet = replace(params, hysteresis=replace(params.hysteresis, alpha=0.0, beta_per_v=0.0,
                                               gamma_per_v=0.0, rest="virgin"),
                    creep=replace(params.creep, per_decade=0.0),
                    sensor=replace(sensor, noise_nm_rms=0.0, lsb_nm=0.0, rate_hz=0.0,
                                   jitter_probability=0.0))
    P = pack_pea(quiet, period_s)
    S = pea_rest_state(quiet, P, K.PEA_S + K.SENSOR_S)
    x0 = S[K.S_X]
    amp = quiet.amplifier
    step_v = 0.01 * (amp.command_max_v - amp.command_min_v)
    n = max(200, 20 * (sensor.delay_periods + 1), round(0.02 / period_s))
    out = np.empty((n, 4))
    zeros, cursor = np.zeros(n * n_sub + 1), np.zeros(2, dtype=np.int64)
    K.pea_run(P, S, np.full(n, amp.rest_v + step_v), out, zeros, zeros, cursor)
    rise = out[-1, 2] - x0
    lag = float(np.sum(out[:, 2] - out[:, 1])) / rise * period_s if rise else 0.0
    return max(0.0, lag) + hold + jitter


def pea_rest_state(params: PEAParams, P: np.ndarray, size: int) -> np.ndarray:
    """States at rest: command held at ``rest_v`` long enough for creep to settle, hysteresis
    virgin (h = 0) or cycled (``hysteresis.rest``), mechanics and sensor filters at
    equilibrium."""
    S = np.zeros(size)
    rest = params.amplifier.rest_v
    S[K.S_UPREV] = S[K.S_VA] = rest
    S[K.S_H] = P[K.P_H0]
    xs = params.mechanics.gain_um_per_v * rest
    x = xs
    for i in range(int(P[K.P_NC])):
        S[K.S_Z + i] = P[K.P_CG + i] * xs
        x += S[K.S_Z + i]
    S[K.S_X] = S[K.S_XIN] = S[K.S_XPREV] = x
    S[K.PEA_S + K.SS_FILT] = x
    return S


class PEASimulator(KernelPlant):
    """A piezo stack on its amplifier, with hysteresis, creep, resonance and a real sensor.

    ``PEASimulator(params, name=..., rate_hz=...)``; presets in `workbench.plants.presets`.
    """

    _channels = (TRUE_DISPLACEMENT, PIEZO_VOLTAGE)
    _sensors = 1

    def __init__(self, params: PEAParams, *, name: str = "pea", rate_hz: float | None = None):
        self.params = params
        self._setup(params, rate_hz)
        self._P = pack_pea(params, self._period_ns * 1e-9)
        self._S0 = pea_rest_state(params, self._P, K.PEA_S + K.SENSOR_S)
        self.info = self._info("pea-simulator", name, params, params)
        self.reset()

    def _run(self, commands: np.ndarray, out: np.ndarray) -> None:
        r = self._rand
        K.pea_run(self._P, self._S, commands, out, r.normal, r.uniform, r.cursor)

