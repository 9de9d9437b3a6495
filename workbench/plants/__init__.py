"""Plants: the Plant protocol, simulators of the papers' rigs, and the plugin door.

`preset_plant` builds a simulator preset; `load_plugin` is the ``py:MODULE:CLASS`` door. The
table of every door (presets, plugins, rigs, model twins) is `workbench.composition.plants`.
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
           "StickSlipSimulator", "PRESETS", "Preset", "preset_plant", "load_plugin",
           "check_conformance", "check_protocol", "simulator_for"]


def simulator_for(params: PEAParams | StickSlipParams, *, name: str,
                  rate_hz: float | None = None):
    """The simulator of ``params``: a `StickSlipSimulator` for `StickSlipParams`, a
    `PEASimulator` for `PEAParams`.

    Parameters
    ----------
    params : PEAParams or StickSlipParams
        The physics.
    name : str
        The plant's name in its `PlantInfo` and logs.
    rate_hz : float, optional
        Control rate, Hz; the parameters' default ``rate_hz`` if None.
    """
    match params:
        case StickSlipParams():
            return StickSlipSimulator(params, name=name, rate_hz=rate_hz)
        case PEAParams():
            return PEASimulator(params, name=name, rate_hz=rate_hz)
    raise TypeError(f"no simulator for {type(params).__name__}")


def preset_plant(name: str, *, args: dict[str, Any] | None = None,
                 rate_hz: float | None = None):
    """Build the simulator preset ``name`` (``p753`` …).

    ``args`` override preset parameters by dotted path (``sensor.noise_nm_rms``);
    ``rate_hz`` sets the control rate (the preset's default if None). Every door a plant comes
    through (plugins, rigs, model twins) is in `workbench.composition.plants`.

    Parameters
    ----------
    name : str
        A key of `PRESETS` (``p753``, ``pk4fyc2``, ``selfsensing250``, ``passd``).
    args : dict of str to value, optional
        Parameter overrides by dotted path, each in the unit its name carries
        (``{"mechanics.payload_g": 260}``).
    rate_hz : float, optional
        Control rate, Hz (1 Hz … 1 MHz).

    Returns
    -------
    PEASimulator or StickSlipSimulator
        A plant of the `Plant` protocol, not yet reset.
    """
    preset = PRESETS.get(name)
    if preset is None:
        raise UnknownPlantError(f"unknown plant preset {name!r}; presets: {', '.join(PRESETS)}")
    params = override(preset.params, args, what=f"plant {name}") if args else preset.params
    return simulator_for(params, name=name, rate_hz=rate_hz)
