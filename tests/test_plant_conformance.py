"""One conformance check, run against every plant the workbench knows."""

import dataclasses
import sys
import threading

import numpy as np
import pytest
from conftest import doc_blocks

from workbench.errors import ConfigError, ProtocolError, UnknownPlantError
from workbench.composition import make_plant
from workbench.plants import PRESETS, check_conformance
from workbench.plants.protocol import Sample
from workbench.rigs.emulator import Device, PtyServer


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


def _twin(tmp_path, form="hysteretic"):
    """The model twin of a NARMAX model with random weights, saved and loaded as a user's
    `--plant model:models/NAME` would be (creep gains non-zero so its state matters)."""
    from workbench.models import artifacts
    from workbench.models.features import Scales
    from workbench.models.narmax import NarmaxConfig, NarmaxModel, initial_theta

    config = NarmaxConfig(form=form, na=3, nb=2, hidden=4)
    theta = initial_theta(config, seed=3)
    theta[-3:] = [0.02, 0.01, 0.03]
    model = NarmaxModel(config, Scales(50.0, 15.0, 6.0, 2.0, 0.3, 0.02), 5000.0, theta)
    ranges = {"command": [0.0, 100.0], "displacement": [0.0, 15.0]}
    artifacts.save(model, tmp_path / "models" / "twin", dataset={"id": "x@v1", "ranges": ranges},
                   report={})
    return make_plant("model:models/twin", resolve=lambda p: tmp_path / p)


@pytest.mark.parametrize("form", ["hysteretic", "paper"])
def test_the_model_twin_conforms(tmp_path, form):
    plant = _twin(tmp_path, form)
    assert plant.info.kind == "model" and plant.info.rate_hz == 5000.0
    assert (plant.info.command_min_v, plant.info.command_max_v) == (0.0, 100.0)
    assert check_conformance(plant) == []


def test_conformance_catches_a_twin_that_forgets_its_reset(tmp_path):
    plant = _twin(tmp_path)
    plant.reset()
    rest = plant.info.rest_v

    def forgetful(seed=None):  # restarts the clock but keeps the model's past outputs
        plant.k = 0
        return Sample(0, rest, plant.y, {})

    plant.reset = forgetful
    assert any("reproduce" in p or "bit-identical" in p for p in check_conformance(plant))


@pytest.fixture
def rig():
    """The GCS rig as a plant, host-paced at 1 kHz through the emulator on a real pty."""
    server = PtyServer(Device(make_plant("p753"), name="p753"), baud=460800)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    plant = make_plant(f"gcs:{server.tty}?baud=460800", rate_hz=1000.0)
    yield plant
    plant.close()
    server.close()  # its ticker stops (it would tick, and warn of a slipping clock, for good)


def test_the_gcs_rig_conforms_through_the_emulator(rig):
    assert rig.info.kind == "gcs" and not rig.info.simulated
    assert (rig.info.command_min_v, rig.info.command_max_v) == (-20.0, 120.0)  # VMI?/VMA?
    assert check_conformance(rig, n=100) == []


def test_conformance_catches_a_rig_that_sends_unclamped_commands(rig):
    # a rig told of a narrower range (0…100 V) than the device's that still clamps to the
    # device's: the commands it applies leave its declared range
    rig.info = dataclasses.replace(rig.info, command_min_v=0.0, command_max_v=100.0)
    rig._clamp = lambda u: min(120.0, max(-20.0, u))
    problems = check_conformance(rig, n=40)
    assert any("clip" in p for p in problems), problems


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
