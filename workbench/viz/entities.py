"""Entity paths, derived from `workbench.signals.Channel` names — never retyped elsewhere.

A session's signals live under ``signals/<channel>``, a controller's internals (``ctl.*``
channels) under ``controller/<name>``, derived series under ``derived/<name>``. Several logs
in one recording each get a prefix ``logs/<label>/``.
"""

from __future__ import annotations

from workbench.signals import REFERENCE, T_NS, Channel

TIMELINE = "time"  # the session clock, t_ns since the plant's reset
SAMPLE_TIMELINE = "sample"
LOOP = "loop/hysteresis"
METADATA = "metadata"
CONTROLLER_PREFIX = "ctl."
COMPUTE = "ctl.compute_us"  # the trial loop's own channel (workbench.trials.COMPUTE)


def channel_path(channel: Channel | str, prefix: str = "") -> str:
    name = channel.name if isinstance(channel, Channel) else channel
    if name.startswith(CONTROLLER_PREFIX):
        return f"{prefix}controller/{name[len(CONTROLLER_PREFIX):]}"
    return f"{prefix}signals/{name}"


def derived_path(name: str, prefix: str = "") -> str:
    return f"{prefix}derived/{name}"


ERROR = "error"  # reference − displacement, when a log has a reference


def log_prefix(label: str) -> str:
    safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in label)
    return f"logs/{safe}/"


def plotted(names: list[str]) -> list[str]:
    """The channels worth a time series (everything but the clock)."""
    return [n for n in names if n != T_NS.name]


def has_reference(names: list[str]) -> bool:
    return REFERENCE.name in names
