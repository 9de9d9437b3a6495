"""The controller interface every controller implements, live and in replay.

``reset(*, measurement, command)`` puts the controller at the plant's rest state (the first
sample of a trial); ``step(*, reference, measurement) -> command`` is called once per control
period with the reference preview ``reference[0] = r(k), reference[1] = r(k+1) …`` (at least
``preview`` values; the sample y(k) that the command u(k) will produce should equal r(k)) and
the latest measurement y(k−1) of the channel the controller ``tracks``. After each step
``internals`` holds the values worth logging (same keys every step, floats), described by
``channels``. A controller that needs every channel of a sample, not only the tracked one,
sets ``observes`` and gets ``observe(sample)`` before each step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from workbench.signals import DISPLACEMENT, Channel, Role


@dataclass(frozen=True)
class Limits:
    """What a command may be: the plant's range [V], and its slew limit per control period
    [V/period]."""

    lo: float
    hi: float
    slew_per_step: float = math.inf

    def clamp(self, command: float, previous: float) -> float:
        """``command`` [V] limited in slew from ``previous`` [V], then to [lo, hi]."""
        if command - previous > self.slew_per_step:
            command = previous + self.slew_per_step
        elif previous - command > self.slew_per_step:
            command = previous - self.slew_per_step
        return min(self.hi, max(self.lo, command))

    @classmethod
    def of(cls, info) -> Limits:
        """The limits of a plant from its `PlantInfo`."""
        slew = info.slew_v_per_s / info.rate_hz if math.isfinite(info.slew_v_per_s) else math.inf
        return cls(info.command_min_v, info.command_max_v, slew)


# `--set` options of controllers that name another model folder (workspace-relative paths)
MODEL_OPTIONS = ("pea_model", "mfnn2")


def internal(name: str, unit: str, description: str) -> Channel:
    """A controller internal as a log channel (``ctl.`` prefix keeps it apart from signals)."""
    return Channel(f"ctl.{name}", unit, Role.STATE, description)


@runtime_checkable
class Controller(Protocol):
    """What the closed loop (`workbench.loop.closed_loop`) drives.

    Attributes
    ----------
    name : str
        The controller's table name (``pid``, ``nmpc`` …).
    preview : int
        Reference samples it needs per step.
    channels : tuple of Channel
        Its internals as log channels (``ctl.`` names).
    internals : dict of str to float
        The internals after the last step, keyed by channel name without ``ctl.``.
    tracks : str
        The channel it makes follow the reference (``displacement``; ``end_effector`` for
        stick–slip positioning).
    divergence_slack_um : float
        How far beyond the reference's span the tracked channel may stray before the loop
        calls the run diverged [um].
    oscillation_check : bool
        Whether the loop's envelope detector may stop the run for an error that swings; a
        stick–slip positioner's error swings by design (each slip drags the end-effector
        back), so it turns the check off and keeps the span bound.
    observes : bool
        Whether ``observe(sample)`` wants every sample before the step.
    """

    name: str
    preview: int
    channels: tuple[Channel, ...]
    internals: dict[str, float]
    tracks: str
    divergence_slack_um: float
    oscillation_check: bool
    observes: bool

    def reset(self, *, measurement: float, command: float) -> None:
        """Start from rest: clear the state, remembering where the stage and command are.

        Parameters
        ----------
        measurement : float
            The displacement reading at rest [µm] (the tracked channel's, see ``tracks``).
        command : float
            The command the plant holds at rest [V].
        """

    def step(self, *, reference: np.ndarray, measurement: float) -> float:
        """One control period: the next command.

        Parameters
        ----------
        reference : numpy.ndarray
            Shape (preview,): r(k), r(k+1), … [µm], the reference over the controller's
            preview window (the loop pads the last value past the end).
        measurement : float
            The latest reading y(k) [µm].

        Returns
        -------
        float
            The command u(k) [V], within the controller's limits.
        """

    def observe(self, sample) -> None: ...

    def describe(self) -> dict: ...


class ControllerBase:
    """The defaults of the protocol's optional parts: tracks the displacement, 1 µm of
    divergence slack, no per-sample observation."""

    tracks: str = DISPLACEMENT.name
    divergence_slack_um: float = 1.0
    oscillation_check: bool = True
    observes: bool = False
    preview: int = 1

    def observe(self, sample) -> None:
        """Called with every sample before `step` when ``observes`` is set."""
