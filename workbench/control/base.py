"""The controller interface every controller implements, live and in replay.

``reset(*, measurement, command)`` puts the controller at the plant's rest state (the first
sample of a trial); ``step(*, reference, measurement) -> command`` is called once per control
period with the reference preview ``reference[0] = r(k), reference[1] = r(k+1) …`` (at least
``preview`` values; the sample y(k) that the command u(k) will produce should equal r(k)) and
the latest measurement y(k−1). After each step ``internals`` holds the values worth logging
(same keys every step, floats), described by ``channels``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

from workbench.signals import Channel, Role


@dataclass(frozen=True)
class Limits:
    """What a command may be: the plant's range, and its slew limit per control period."""

    lo: float
    hi: float
    slew_per_step: float = math.inf

    def clamp(self, command: float, previous: float) -> float:
        if command - previous > self.slew_per_step:
            command = previous + self.slew_per_step
        elif previous - command > self.slew_per_step:
            command = previous - self.slew_per_step
        return min(self.hi, max(self.lo, command))

    @classmethod
    def of(cls, info) -> Limits:
        slew = info.slew_v_per_s / info.rate_hz if math.isfinite(info.slew_v_per_s) else math.inf
        return cls(info.command_min_v, info.command_max_v, slew)


# `--set` options of controllers that name another model folder (workspace-relative paths)
MODEL_OPTIONS = ("pea_model", "mfnn2")


def internal(name: str, unit: str, description: str) -> Channel:
    """A controller internal as a log channel (``ctl.`` prefix keeps it apart from signals)."""
    return Channel(f"ctl.{name}", unit, Role.STATE, description)


@runtime_checkable
class Controller(Protocol):
    name: str
    preview: int  # reference samples it needs per step
    channels: tuple[Channel, ...]
    internals: dict[str, float]

    def reset(self, *, measurement: float, command: float) -> None: ...

    def step(self, *, reference, measurement: float) -> float: ...

    def describe(self) -> dict: ...
