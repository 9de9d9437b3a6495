"""One conformance check, run against every plant the workbench knows."""

import sys

import numpy as np
import pytest
from conftest import doc_blocks

from workbench.errors import ConfigError, ProtocolError, UnknownPlantError
from workbench.composition import make_plant
from workbench.plants import PRESETS, check_conformance


@pytest.fixture
def doc_plugin(tmp_path, monkeypatch):
    """The complete plugin example of docs/plants.md, saved as my_plant.py."""
    source = next(b for b in doc_blocks("plants.md") if "class BacklashLag" in b)
    (tmp_path / "my_plant.py").write_text(source)
    monkeypatch.chdir(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    yield "py:my_plant:BacklashLag"
    sys.modules.pop("my_plant", None)


@pytest.mark.parametrize("name", list(PRESETS))
@pytest.mark.parametrize("rate", [None, 3000.0])
def test_presets_conform(name, rate):
    assert check_conformance(make_plant(name, rate_hz=rate)) == []


def test_documented_plugin_conforms(doc_plugin):
    plant = make_plant(doc_plugin, args={"tau_s": 0.005}, rate_hz=2000.0)
    assert plant.info.rate_hz == 2000.0
    assert check_conformance(plant) == []


def test_conformance_catches_a_plant_whose_simulate_differs_from_stepping(doc_plugin):
    plant = make_plant(doc_plugin)

    def wrong_simulate(commands):
        block = type(plant).simulate(plant, commands)
        block["displacement"] = block["displacement"] + 1e-12
        return block

    plant.simulate = wrong_simulate
    assert any("bit-identical" in p for p in check_conformance(plant))


def test_conformance_catches_a_plant_that_does_not_clip(doc_plugin):
    plant = make_plant(doc_plugin)
    original = plant.step
    plant.step = lambda u: original(u)._replace(command_v=u)  # reports what it was asked
    assert any("clip" in p for p in check_conformance(plant))


def test_plugin_errors_say_what_is_wrong(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    (tmp_path / "broken_plant.py").write_text("class NoStep:\n    info = None\n"
                                              "    def reset(self, seed=None): pass\n")
    with pytest.raises(ProtocolError, match="no method step"):
        make_plant("py:broken_plant:NoStep")
    with pytest.raises(UnknownPlantError, match="no class 'Missing'"):
        make_plant("py:broken_plant:Missing")
    with pytest.raises(UnknownPlantError, match="cannot import module"):
        make_plant("py:no_such_module:X")
    with pytest.raises(UnknownPlantError, match="py:MODULE:CLASS"):
        make_plant("py:only_module")
    sys.modules.pop("broken_plant", None)


def test_plugin_arguments_are_checked(doc_plugin):
    with pytest.raises(ConfigError, match="takes no argument 'bogus'"):
        make_plant(doc_plugin, args={"bogus": 1})


def test_unknown_preset_and_parameter():
    with pytest.raises(UnknownPlantError, match="presets: p753"):
        make_plant("p999")
    with pytest.raises(ConfigError, match="unknown parameter 'mechanics.mass'"):
        make_plant("p753", args={"mechanics.mass": 1})
    with pytest.raises(ConfigError, match="ambiguous"):
        make_plant("passd", args={"noise_nm_rms": 1})


def test_step_rejects_non_finite_and_simulate_rejects_bad_shapes():
    plant = make_plant("p753")
    with pytest.raises(RuntimeError):
        plant.simulate(np.array([1.0, np.nan]))
    with pytest.raises(RuntimeError):
        plant.simulate(np.ones((2, 2)))
