"""Which latency a run's readings have: declared by the plant, or identified with the model.

A plant declares its reading latency in `PlantInfo.latency_s` (the presets from their
sensors, a plugin that fills the field). Where it does not, a NARMAX or multi-step model
identified on it records the delay it found (`workbench train narmax` its input delay, `train
multistep` its nk; ``latency`` in the artifact). The declared value wins: it is a property of
the stage, where an identified delay is only what an input–output record shows. Without either
the latency is taken as 0, and the run says so.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from workbench.models.delay import model_latency
from workbench.signals import DISPLACEMENT

DECLARED, IDENTIFIED, NONE = "declared", "identified", "none"


@dataclass(frozen=True)
class ReadingLatency:
    """A reading's latency [s], where it comes from (``declared``, ``identified``, ``none``)
    and in words how it was found."""

    seconds: float
    source: str
    detail: str

    def periods(self, rate_hz: float) -> float:
        """The latency in control periods."""
        return max(0.0, self.seconds * rate_hz)

    def as_dict(self, rate_hz: float) -> dict[str, Any]:
        return {"s": self.seconds, "periods": self.periods(rate_hz), "source": self.source,
                "detail": self.detail}


def reading_latency(info, model=None, channel: str = DISPLACEMENT.name) -> ReadingLatency:
    """The latency of ``channel``'s readings on the plant ``info`` describes, for a run with
    ``model`` (or none)."""
    declared = info.reading_latency_s(channel)
    if declared is not None:
        return ReadingLatency(float(declared), DECLARED, f"declared by {info.name}")
    record = model_latency(model) if channel == DISPLACEMENT.name else None
    if record is not None:
        return ReadingLatency(float(record["s"]), IDENTIFIED,
                              f"from the model ({record.get('detail', record.get('source'))})")
    return ReadingLatency(0.0, NONE, f"{info.name} declares no reading latency and no model "
                          "identified one: readings taken as measured at their t_ns")
