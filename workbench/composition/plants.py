"""The one plant table: every door a plant comes through, for acquisition, trials and replay.

``p753`` (a simulator preset), ``py:MODULE:CLASS`` (a user's plugin, the one documented door
that imports code), ``gcs:PORT[?…]`` (a real PI controller over a serial link) and
``model:models/NAME`` (an identified model stepped as a digital twin). Which door a spec
takes is read off its prefix from the visible table `DOORS`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from workbench.errors import ConfigError, UnknownPlantError
from workbench.plants import PRESETS, load_plugin, preset_plant

MODEL = "model:"
PLUGIN = "py:"
RIG = "gcs:"


@dataclass(frozen=True)
class PlantSpec:
    """What names a plant: ``spec`` (a preset, ``py:…``, ``gcs:…``, ``model:…``), its
    arguments (preset overrides or plugin constructor arguments) and the control rate [Hz]
    (None: the plant's own)."""

    spec: str
    args: dict[str, Any] = field(default_factory=dict)
    rate_hz: float | None = None

    @property
    def door(self) -> str:
        """The prefix of the door this spec takes (``""`` for a preset)."""
        return next((p for p in DOORS if self.spec.startswith(p)), "")

    @property
    def live(self) -> bool:
        """A real device: what it does is not a function of the command line."""
        return self.door == RIG

    @property
    def runs_code(self) -> bool:
        """Building it imports a module (a plugin)."""
        return self.door == PLUGIN


def _rig(spec: PlantSpec, **_):
    from workbench.rigs import GcsPlant

    if spec.args:
        raise UnknownPlantError(f"{spec.spec}: a real controller takes no --plant-arg; its "
                                "options go in the spec, e.g. gcs:PORT?baud=115200&axis=1")
    return GcsPlant(spec.spec, rate_hz=spec.rate_hz)


def _plugin(spec: PlantSpec, **_):
    return load_plugin(spec.spec, spec.args, spec.rate_hz)


def _model(spec: PlantSpec, *, resolve: Callable[[str], Path],
           rest: tuple[float, float] | None = None,
           command_range: tuple[float, float] | None = None):
    from workbench.models.artifacts import load
    from workbench.models.narmax import NarmaxModel
    from workbench.models.twin import ModelPlant

    if spec.args:
        raise ConfigError(f"{spec.spec}: a model twin takes no --plant-arg")
    model = load(resolve(spec.spec[len(MODEL):]))
    if not isinstance(model, NarmaxModel):
        raise ConfigError(f"{spec.spec} is a {model.family} model; a twin steps a NARMAX "
                          "model (`workbench train narmax …`)")
    rate = float(model.rate_hz)
    if spec.rate_hz is not None and abs(spec.rate_hz - rate) > 1e-9 * rate:
        raise ConfigError(f"{spec.spec} was identified at {rate:g} Hz; a twin runs at that rate "
                          f"(drop --rate {spec.rate_hz:g})")
    if rest is None:
        rest = model_rest(model)
    return ModelPlant(model, name=spec.spec, rest=rest, command_range=command_range)


def model_rest(model) -> tuple[float, float]:
    """Where a twin rests when no log says: the low end of the model's training ranges
    (command [V], displacement [um]) — a stage at rest sits at the bottom of its loop."""
    ranges = model.artifact["dataset"].get("ranges", {})
    if "command" not in ranges or "displacement" not in ranges:
        raise ConfigError("this model records no training ranges; retrain it with this version")
    return float(ranges["command"][0]), float(ranges["displacement"][0])


DOORS: dict[str, Callable[..., Any]] = {PLUGIN: _plugin, RIG: _rig, MODEL: _model}


def build_plant(spec: PlantSpec, *, resolve: Callable[[str], Path] = Path,
                rest: tuple[float, float] | None = None,
                command_range: tuple[float, float] | None = None):
    """Build the plant ``spec`` names.

    Parameters
    ----------
    spec : PlantSpec
        The spec, its arguments and rate.
    resolve : callable
        Turns a ``model:`` path into a file path (the workspace's input rule).
    rest, command_range : (float, float), optional
        A twin's rest (command [V], displacement [um]) and command range [V] (a replayed log's);
        by default the model's training data decides.
    """
    door = DOORS.get(spec.door)
    if door is not None:
        return door(spec, resolve=resolve, rest=rest, command_range=command_range)
    if spec.spec not in PRESETS:
        raise UnknownPlantError(f"unknown plant {spec.spec!r}; presets: {', '.join(PRESETS)}; a "
                                "plugin py:MODULE:CLASS; a controller gcs:PORT; or a model twin "
                                "model:models/NAME (see `workbench plants list`)")
    return preset_plant(spec.spec, args=spec.args, rate_hz=spec.rate_hz)
