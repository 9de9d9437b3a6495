"""Plants: the Plant protocol, simulators of the papers' rigs, and the plugin door.

`make_plant` chooses an implementation from a visible table: a preset name, ``py:MODULE:CLASS``
for a user's own plant. Real rigs (``gcs:PORT``) join the table in `workbench.rigs`.
"""

from __future__ import annotations

from typing import Any

from workbench.config import override
from workbench.errors import UnknownPlantError
from workbench.plants.conformance import check_conformance, check_protocol
from workbench.plants.params import PEAParams, StickSlipParams
from workbench.plants.pea import PEASimulator
from workbench.plants.plugins import load_plugin
from workbench.plants.presets import PRESETS, Preset
from workbench.plants.protocol import Block, Plant, PlantBase, PlantInfo, Sample, SteppedPlant
from workbench.plants.stickslip import StickSlipSimulator

__all__ = ["Block", "Plant", "PlantBase", "PlantInfo", "Sample", "SteppedPlant", "PEASimulator",
           "StickSlipSimulator", "PRESETS", "Preset", "make_plant", "check_conformance",
           "check_protocol", "simulator_for"]


def simulator_for(params: PEAParams | StickSlipParams, *, name: str,
                  rate_hz: float | None = None):
    match params:
        case StickSlipParams():
            return StickSlipSimulator(params, name=name, rate_hz=rate_hz)
        case PEAParams():
            return PEASimulator(params, name=name, rate_hz=rate_hz)
    raise TypeError(f"no simulator for {type(params).__name__}")


def make_plant(spec: str, *, args: dict[str, Any] | None = None, rate_hz: float | None = None):
    """Build the plant ``spec`` names: a preset (``p753``), or ``py:MODULE:CLASS``.

    ``args`` override preset parameters by dotted path (``sensor.noise_nm_rms``) or are the
    plugin's constructor arguments; ``rate_hz`` sets the control rate (preset default if None).
    """
    args = dict(args or {})
    if spec.startswith("py:"):
        return load_plugin(spec, args, rate_hz)
    if spec.startswith("gcs:"):  # a real controller (workbench.rigs); no preset parameters
        from workbench.rigs import GcsPlant

        if args:
            raise UnknownPlantError(f"{spec}: a real controller takes no --plant-arg; its "
                                    "options go in the spec, e.g. gcs:PORT?baud=115200&axis=1")
        return GcsPlant(spec, rate_hz=rate_hz)
    preset = PRESETS.get(spec)
    if preset is None:
        known = ", ".join(PRESETS)
        raise UnknownPlantError(f"unknown plant {spec!r}; presets: {known}; a plugin "
                                "py:MODULE:CLASS; or a controller gcs:PORT (see `workbench "
                                "plants list`)")
    params = override(preset.params, args, what=f"plant {spec}") if args else preset.params
    return simulator_for(params, name=spec, rate_hz=rate_hz)
