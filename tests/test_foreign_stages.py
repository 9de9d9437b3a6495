"""Stages that are not presets (`tests/stages/`, behind the ``py:`` plugin door): each conforms
and declares its latency or leaves it to identification; the robust PID tuned on a twin holds
every one of them; and one goes the whole way through `rig emulate` on a pty — acquire,
identify, then a PID and an NMPC trial host-paced over the link.

The full demonstration (every stage simulated and emulated, default models, NMPC against the
robust PID) is ``tools/foreign_stages.py``; these tests keep to seconds."""

import json
import os
import re
import subprocess
import sys
import time

import numpy as np
import pytest
from conftest import ROOT
from conftest import run_main as run_cli  # in this process (the emulators get their own)

from workbench.composition import make_plant
from workbench.logs import read_log
from workbench.control.base import Limits
from workbench.control.pid import PidController
from workbench.loop import Divergence, closed_loop
from workbench.models.delay import input_delay
from workbench.plants import check_conformance
from workbench.tuning.pid import autotune_pid

STAGES = ROOT / "tests" / "stages"
sys.path.insert(0, str(STAGES))

FOREIGN = {  # spec: the latency it declares (None: left to identification)
    "py:pi_stage:PrandtlIshlinskiiStage": 0.0,
    "py:creep_stage:CreepResonanceStage": 1 / (2 * np.pi * 3000.0),
    "py:midperiod_stage:MidPeriodStage": 0.377e-3,  # its step response's (see the stage)
    "py:late_stage:LateJitterStage": None,
}


def _reference(rate: float, seconds: float = 1.2) -> np.ndarray:
    t = np.arange(1, round(seconds * rate) + 1) / rate
    ramp = np.minimum(t / 0.1, 1.0)  # from rest to the sine's trough, then the sine
    return ramp * (10.0 - 6.0 * np.cos(2 * np.pi * 1.0 * np.maximum(t - 0.1, 0.0)))


@pytest.mark.parametrize("spec", FOREIGN)
def test_a_foreign_stage_conforms_and_declares_its_latency(spec):
    plant = make_plant(spec)
    assert check_conformance(plant) == []
    assert plant.info.latency_s == (pytest.approx(FOREIGN[spec], rel=0.01)
                                    if FOREIGN[spec] is not None else None)
    plant.reset(0)
    block = plant.simulate(np.linspace(0, 100, 200))
    assert np.ptp(block["true_displacement"]) > 10  # a stage of tens of µm


def test_identification_finds_the_late_stage_two_periods_and_the_duhem_one():
    rng = np.random.default_rng(4)
    u = np.clip(np.repeat(rng.uniform(10, 90, 1500), 4), 0, 100)  # 6 s of 250 Hz steps
    late = make_plant("py:late_stage:LateJitterStage")
    late.reset(1)
    assert input_delay([(u, late.simulate(u)["displacement"])])[0] == 2
    shared = [p / "shared" / "stages" for p in (ROOT.parent, ROOT.parent.parent)]
    found = [p for p in shared if (p / "duhem_stage.py").exists()]
    if not found:
        pytest.skip("../shared/stages/duhem_stage.py is not beside this checkout")
    sys.path.insert(0, str(found[0]))
    duhem = make_plant("py:duhem_stage:DuhemStage")
    duhem.reset(1)
    assert input_delay([(u * 1.5, duhem.simulate(u * 1.5)["displacement"])])[0] == 1


@pytest.mark.parametrize("spec", FOREIGN)
def test_the_robust_pid_tuned_on_a_twin_holds_the_stage(spec):
    """Tuned on another instance (another noise seed), run on the stage with a trial's
    detectors (span and envelope): it completes and tracks a 1 Hz sine."""
    stage = make_plant(spec)
    rate = stage.info.rate_hz
    ref = _reference(rate)
    report = autotune_pid(lambda: make_plant(spec), ref, seed=5, settle_n=round(0.1 * rate),
                          derivative=False, noise_um=0.003)
    divergence = Divergence.for_reference(ref, rate).with_envelope(rate_hz=rate,
                                                                   floor_um=0.1 * 13.0)
    pid = PidController(report.config, Limits.of(stage.info), rate)
    run = closed_loop(stage, pid, ref, seed=6, divergence=divergence)
    assert run.status == "completed", run.reason
    n0 = round(0.3 * rate)
    e = ref[n0:] - run.columns["true_displacement"][1 + n0:]
    assert float(np.sqrt(np.mean(e ** 2))) < 1.2  # a tenth of the sine's 12 µm peak to peak
    assert report.robust["margins"]["gain_margin"] >= 2.0


def _emulate(link, *args):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), str(STAGES)])}
    proc = subprocess.Popen([sys.executable, "-m", "workbench", "rig", "emulate", *args,
                             "--link", str(link)], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, env=env)
    for _ in range(600):
        if link.exists():
            break
        time.sleep(0.05)
    time.sleep(0.3)  # the link exists a moment before the device serves it
    return proc


@pytest.fixture
def emulated_pi_stage(tmp_path):
    """`rig emulate` with the Prandtl–Ishlinskii stage at 2 kHz on a pty at 921600 baud."""
    proc = _emulate(tmp_path / "stage0", "--plant", "py:pi_stage:PrandtlIshlinskiiStage",
                    "--plant-arg", "rate_hz=2000", "--baud", "921600")
    yield tmp_path / "stage0"
    proc.kill()
    proc.wait()


def test_a_host_paced_reading_measures_the_command_of_its_own_period(tmp_path):
    """Behind the emulator a stage that is y = 0.2·u within its own 1 kHz step, host-paced at
    100 Hz over 115200 baud: every reading is 0.2 × the command of its own period. (Sending
    SVA and POS? back to back at the tick, most readings came before the emulated stage had
    taken the new command: a mixture of u(k) and u(k − 1).)"""
    link = tmp_path / "lag0"
    proc = _emulate(link, "--plant", "py:lagged_stage:LaggedStage", "--plant-arg", "delay=0",
                    "--plant-arg", "pole=0", "--plant-arg", "noise_um=0")
    try:
        ws = tmp_path / "ws"
        run_cli("acquire", "--plant", f"gcs:{link}", "--excitation", "aprbs", "--hold", "0.02",
                "--max-hold", "0.1", "--duration", "1.5", "--settle", "0.1", "--seed", "2", "--out", "runs/a.mcap", "--workspace",
                ws, timeout=120)
    finally:
        proc.kill()
        proc.wait()
    frame = read_log(ws / "runs" / "a.mcap").frame()
    u, y = frame["command"].to_numpy()[1:], frame["displacement"].to_numpy()[1:]
    assert np.ptp(u) > 20 and np.max(np.abs(y - 0.2 * u)) < 1e-5


def _require_real_time(output: str, share: float = 0.05) -> None:
    """The test's premise is a real-time record: when the host could not keep the pace (the
    rig plant warns "N of M host-paced steps … came more than a period late"), the record is
    the machine's load, not the stage's dynamics, and nothing about identification follows."""
    late = re.search(r"(\d+) of (\d+) host-paced steps", output)
    if late and int(late[1]) > share * int(late[2]):
        pytest.skip(f"this machine did not keep the 500 Hz host pace ({late[1]} of {late[2]} "
                    "steps more than a period late): the record is not a real-time one")


def test_a_foreign_stage_end_to_end_through_the_emulator(emulated_pi_stage, tmp_path):
    """Host-paced at 500 Hz over the link: the record identifies, the tuned PID passes its
    check on the device and completes, and the NMPC tracks it closer."""
    spec = f"gcs:{emulated_pi_stage}?baud=921600&rate=500&timeout=2"  # a loaded machine stalls
    ws = tmp_path / "ws"
    acq = run_cli("acquire", "--plant", spec, "--excitation", "multisine", "--band", "0.5:40",
                  "--duration", "6", "--seed", "3", "--out", "runs/id.mcap", "--workspace", ws,
                  timeout=120)
    _require_real_time(acq.stdout + acq.stderr)
    run_cli("datasets", "create", "id", "--from", "runs/id.mcap", "--workspace", ws)
    out = run_cli("train", "narmax", "--dataset", "id", "--out", "models/m", "--hidden", "6",
                  "--windows", "200,1000", "--max-iter", "25", "--json", "--workspace", ws,
                  timeout=600)
    assert json.loads(out.stdout)["latency"]["source"] == "identified"
    trials = {}
    for controller in ("pid", "nmpc"):
        out = run_cli("trial", "--plant", spec, "--controller", controller, "--model",
                      "models/m", "--reference", "sine", "--frequency", "1", "--amplitude", "6",
                      "--offset", "10", "--duration", "2", "--out", f"runs/{controller}.mcap",
                      "--json", "--workspace", ws, timeout=300)
        trials[controller] = json.loads(out.stdout)
    pid, nmpc = trials["pid"], trials["nmpc"]
    assert pid["status"] == nmpc["status"] == "completed"
    assert pid["controller"]["tuning"]["verified"]["passed"]
    assert nmpc["rmse"] * 3 <= pid["rmse"]


def test_a_multistep_model_records_the_latency_it_was_identified_with(tmp_path):
    """`train multistep` finds the reading's latency in the record (its nk) on a stage that
    declares none; the artifact records it as the NARMAX's does, so a trial run with that
    model aligns readings by it instead of saying no model identified one."""
    from workbench.composition.latency import reading_latency
    from workbench.models import artifacts

    ws, spec = tmp_path / "ws", "py:lagged_stage:LaggedStage"
    run_cli("acquire", "--plant", spec, "--rate", "250", "--excitation", "multisine", "--band",
            "0.2:20", "--duration", "8", "--seed", "3", "--out", "runs/a.mcap", "--workspace",
            ws)
    run_cli("datasets", "create", "a", "--from", "runs/a.mcap", "--workspace", ws)
    out = run_cli("train", "multistep", "--dataset", "a", "--out", "models/ms", "--max-iter",
                  "5", "--json", "--workspace", ws)
    latency = json.loads(out.stdout)["latency"]
    assert (latency["source"], latency["nk"]) == ("identified", 1)
    assert latency["s"] == pytest.approx(1 / 250)
    model = artifacts.load(ws / "models" / "ms")
    found = reading_latency(make_plant(spec, rate_hz=250.0).info, model)
    assert (found.source, found.periods(250.0)) == ("identified", pytest.approx(1.0))
