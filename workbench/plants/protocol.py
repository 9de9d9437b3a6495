"""The Plant protocol: what every simulator, serial rig and user plugin provides.

A plant is stepped at a fixed control period. ``step(command_v)`` holds the command for one
period and returns the `Sample` at the period's end; ``simulate(commands)`` does the same for a
whole array and must give bit-identical results to stepping (the conformance check verifies
it). Row ``k`` of a simulated block is the sample returned by the ``k``-th step.

Timing convention (also the session-log convention, docs/log-format.md): a sample at ``t_ns``
carries the measurement available at ``t_ns`` and the command that was held over the period
ending at ``t_ns``. A reading may have measured the stage earlier than ``t_ns``: its *latency*
(a sensor's filter and delay, a link's transport) is what a plant declares in
``PlantInfo.latency_s``, so that controllers aim the stage, not the reading, at the reference
and metrics compare each reading with the reference at the instant it measured.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, NamedTuple, Protocol, runtime_checkable

import numpy as np

from workbench.errors import PlantError
from workbench.signals import COMMAND, DISPLACEMENT, T_NS, Channel

Block = dict[str, np.ndarray]
"""Columnar samples: ``t_ns`` (int64), ``command``, ``displacement`` and the plant's state
channels (float64), all of one length."""


class Sample(NamedTuple):
    """One control period's outcome.

    ``t_ns``: time of the measurement since ``reset`` [ns]; ``command_v``: command actually
    applied over the period that just ended, after clipping and slew limiting [V];
    ``displacement_um``: displacement as a controller receives it [um]; ``states``: further
    channels by name (simulators: ``true_displacement`` and other states).
    """

    t_ns: int
    command_v: float
    displacement_um: float
    states: dict[str, float]


@dataclass(frozen=True)
class PlantInfo:
    """Static description of a plant, recorded in every session log.

    ``channels`` lists the state channels beyond command and displacement, in the order
    ``simulate`` returns them. ``parameters`` holds everything needed to rebuild the plant.

    ``latency_s`` is the displacement reading's latency [s]: how long before ``t_ns`` the
    reading measured the stage (a sensor's group delay, sample-and-hold and delay). ``None``
    means the plant does not say (a plugin that leaves it out, a real stage): then a model
    identified from its data supplies it (`workbench train narmax` records the input delay it
    finds), or it is taken as 0. ``latencies_s`` holds the same for other measured channels
    by name (a stick–slip positioner's end-effector sensor).
    """

    kind: str
    name: str
    rate_hz: float
    command_min_v: float
    command_max_v: float
    slew_v_per_s: float = math.inf
    rest_v: float = 0.0
    simulated: bool = True
    channels: tuple[Channel, ...] = ()
    parameters: dict[str, Any] = field(default_factory=dict)
    latency_s: float | None = None
    latencies_s: dict[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for name, value in (("latency_s", self.latency_s), *self.latencies_s.items()):
            if value is not None and not (isinstance(value, (int, float))
                                          and math.isfinite(value)):
                raise PlantError(f"plant {self.name}: the reading latency of {name} must be a "
                                 f"finite number of seconds (or None), got {value!r}")

    def reading_latency_s(self, channel: str = DISPLACEMENT.name) -> float | None:
        """The declared latency [s] of the reading of ``channel`` (None: not declared)."""
        return self.latency_s if channel == DISPLACEMENT.name else self.latencies_s.get(channel)

    @property
    def period_ns(self) -> int:
        return period_ns(self.rate_hz)

    def all_channels(self) -> tuple[Channel, ...]:
        return (T_NS, COMMAND, DISPLACEMENT, *self.channels)

    def record(self, spec: str, args: dict[str, Any]) -> dict[str, Any]:
        """The plant as every session log records it (``spec`` and ``args`` as the user gave)."""
        return {"spec": spec, "kind": self.kind, "name": self.name, "simulated": self.simulated,
                "args": args, "command_range_v": [self.command_min_v, self.command_max_v],
                "slew_v_per_s": self.slew_v_per_s if math.isfinite(self.slew_v_per_s) else None,
                "rest_v": self.rest_v, "parameters": self.parameters,
                "latency_s": self.latency_s, "latencies_s": dict(self.latencies_s)}


@runtime_checkable
class Plant(Protocol):
    """What every stage is to the workbench — simulator, rig, plugin or model twin: its
    ``info`` (rate [Hz], command range [V], latency [s], …), ``reset`` and one ``step`` per
    control period. `workbench.plants.conformance.check_conformance` tests an implementation."""

    info: PlantInfo

    def reset(self, seed: int | None = None) -> Sample:
        """Return to the rest state; the returned sample is the measurement at t = 0."""

    def step(self, command_v: float) -> Sample:
        """Hold a command for one control period and return the sample at its end.

        Parameters
        ----------
        command_v : float
            The command [V]; a non-finite one is refused (`PlantError`).
        """

    def simulate(self, commands_v: np.ndarray) -> Block:
        """Step through a command sequence in one call.

        Parameters
        ----------
        commands_v : numpy.ndarray
            Shape (n,), one command per control period [V].

        Returns
        -------
        Block
            Columns of shape (n,): ``t_ns`` [ns], ``command`` [V], ``displacement`` [µm] and
            the channels ``info`` declares; equal to stepping sample by sample.
        """

    def close(self) -> None:
        """Release hardware or threads; a no-op for simulators."""


def period_ns(rate_hz: float) -> int:
    """The control period on the integer-nanosecond clock every plant and log uses.

    Parameters
    ----------
    rate_hz : float
        Control rate [Hz], > 0 and ≤ 1 GHz.

    Returns
    -------
    int
        The period [ns], rounded: 3000 Hz runs at 333 333 ns (3000.003 Hz).
    """
    if not (isinstance(rate_hz, (int, float)) and math.isfinite(rate_hz) and rate_hz > 0):
        raise PlantError(f"control rate must be a positive number of Hz, got {rate_hz!r}")
    period = round(1e9 / rate_hz)
    if period < 1:
        raise PlantError(f"control rate {rate_hz} Hz is above 1 GHz; choose a slower --rate")
    return period


def check_commands(commands_v: np.ndarray) -> np.ndarray:
    """Validate a command array at the plant boundary.

    Parameters
    ----------
    commands_v : numpy.ndarray
        Shape (n,) [V]; refused (`PlantError`) if not 1-D or not finite, naming the index.

    Returns
    -------
    numpy.ndarray
        The commands as a contiguous float64 array, shape (n,).
    """
    commands = np.ascontiguousarray(commands_v, dtype=np.float64)
    if commands.ndim != 1:
        raise PlantError(f"commands must be a 1-D array, got shape {commands.shape}")
    if not np.all(np.isfinite(commands)):
        bad = int(np.flatnonzero(~np.isfinite(commands))[0])
        raise PlantError(f"command {bad} is {commands[bad]}; commands must be finite volts")
    return commands


def check_command(command_v: float) -> float:
    """A command checked at the plant boundary.

    Parameters
    ----------
    command_v : float
        The command [V]; refused (`PlantError`) if it is NaN or infinite.
    """
    value = float(command_v)
    if not math.isfinite(value):
        raise PlantError(f"command {command_v!r} is not a finite voltage")
    return value


class PlantBase:
    """``close`` (a no-op) and context-manager use, for plants that hold no resources."""

    info: PlantInfo

    def close(self) -> None:
        """Release what the plant holds (nothing here)."""

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class SteppedPlant(PlantBase):
    """Base class giving ``simulate`` in terms of ``step``.

    Subclass it when a plant is naturally stepped (a user's model, a host-paced rig):
    implement ``info``, ``reset`` and ``step``, and ``simulate`` equals stepping by
    construction.
    """

    def simulate(self, commands_v: np.ndarray) -> Block:
        """`Plant.simulate` by stepping.

        Parameters
        ----------
        commands_v : numpy.ndarray
            Shape (n,), one command per control period [V].
        """
        commands = check_commands(commands_v)
        samples = [self.step(float(u)) for u in commands]
        return block_from_samples(samples, self.info)


def block_from_samples(samples: list[Sample], info: PlantInfo) -> Block:
    """Samples as a block of columns, each of shape (len(samples),): ``t_ns`` [ns],
    ``command`` [V], ``displacement`` [µm] and the optional channels ``info`` declares."""
    block: Block = {
        T_NS.name: np.array([s.t_ns for s in samples], dtype=np.int64),
        COMMAND.name: np.array([s.command_v for s in samples], dtype=np.float64),
        DISPLACEMENT.name: np.array([s.displacement_um for s in samples], dtype=np.float64),
    }
    for channel in info.channels:
        block[channel.name] = np.array([s.states[channel.name] for s in samples],
                                       dtype=np.float64)
    return block
