"""Simulated piezo stick–slip positioner (PASSD, the device of paper `004_…`).

A P-753-class stack carries a driving object; the end-effector rests on it and is dragged by
LuGre friction. A slow rise of the stack carries the end-effector along (stick); a fast fall
lets the stack slide back underneath it (slip), so a sawtooth advances the end-effector by
roughly one stroke per period, far beyond the stack's own travel. Both displacements are
measured (capacitive sensor on the stack, inductive sensor on the end-effector).
"""

from __future__ import annotations

import dataclasses

import numpy as np

import workbench.plants.kernels as K
from workbench.plants.packing import pack_friction, pack_pea, pack_sensor
from workbench.plants.params import StickSlipParams
from workbench.plants.pea import KernelPlant, pea_rest_state, sensor_latency_s
from workbench.signals import END_EFFECTOR, PIEZO_VOLTAGE, TRUE_DISPLACEMENT, TRUE_END_EFFECTOR

# layout after the stack's own parameters / states
PO2 = K.PEA_P + K.SENSOR_P  # end-effector sensor parameters
FO = PO2 + K.SENSOR_P  # friction parameters
SO2 = K.PEA_S + K.SENSOR_S  # end-effector sensor states
EO = SO2 + K.SENSOR_S  # end-effector states


class StickSlipSimulator(KernelPlant):
    """``StickSlipSimulator(params, name=..., rate_hz=...)``."""

    _channels = (TRUE_DISPLACEMENT, PIEZO_VOLTAGE, END_EFFECTOR, TRUE_END_EFFECTOR)
    _sensors = 2

    def __init__(self, params: StickSlipParams, *, name: str = "passd",
                 rate_hz: float | None = None):
        self.params = params
        pea = params.pea
        self._setup(pea, rate_hz)
        stack = pack_pea(pea, self._period_ns * 1e-9)
        sensor2 = pack_sensor(params.end_effector_sensor, self._dt, self._n_sub,
                              what="end_effector_sensor")
        self._P = np.concatenate([stack, sensor2, pack_friction(params.friction, self._dt)])
        self._S0 = pea_rest_state(pea, self._P, EO + K.EFFECTOR_S)
        self.info = self._info("stick-slip-simulator", name, params, pea)
        self.reset()

    def _run(self, commands: np.ndarray, out: np.ndarray) -> None:
        r = self._rand
        K.stickslip_run(self._P, self._S, commands, out, r.normal, r.uniform, r.cursor,
                        PO2, SO2, FO, EO)

    def _latencies(self, params: StickSlipParams) -> dict[str, float]:
        """The end-effector sensor's latency: as the stack's would be with its parameters
        (the end-effector moves with the stack while they stick)."""
        stack = dataclasses.replace(params.pea, sensor=params.end_effector_sensor)
        return {END_EFFECTOR.name: sensor_latency_s(stack, self._period_ns * 1e-9)}

    def _sensor_offsets(self) -> list[tuple[int, int]]:
        return [(K.PEA_P, K.PEA_S), (PO2, SO2)]

    def _initial_row(self) -> list[float]:
        S = self._S
        return [S[K.S_UPREV], S[K.PEA_S + K.SS_MEAS], S[K.S_X], S[K.S_VA],
                S[SO2 + K.SS_MEAS], S[EO + K.ES_Y] * 1e6]
