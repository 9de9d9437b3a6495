"""The composition root of a controlled run: which plant, which twin, which tuned controller.

`trials`, `replay` and `compare` all build through here — the plant table (`plants`), the
controller table (`controllers`) and the typed request a run is a pure function of
(`request`). Nothing below this floor decides which concrete class a run uses.
"""

from __future__ import annotations

from typing import Any

from workbench.composition.plants import PlantSpec, build_plant


def make_plant(spec: str, *, args: dict[str, Any] | None = None, rate_hz: float | None = None,
               **kwargs):
    """`build_plant` from a spec string: ``make_plant("p753", rate_hz=2000)``."""
    return build_plant(PlantSpec(spec, dict(args or {}), rate_hz), **kwargs)


__all__ = ["PlantSpec", "build_plant", "make_plant"]
