"""The GCS 2.0 path at the byte level: the client against the emulator on a real pty, the
faults a serial link has, and the rig as a plant in acquire and trial — device loss included."""

import json
import os
import signal
import subprocess
import sys
import threading
import time
import tty

import pytest
from conftest import ROOT
from conftest import run_main as run_cli  # in this process (the emulators get their own)

from workbench.errors import DeviceLost, GarbledAnswer, GcsError, LinkTimeout
from workbench.logs import read_log
from workbench.composition import make_plant
from workbench.rigs.emulator import Device, PtyServer
from workbench.rigs.gcs import GcsClient
from workbench.rigs.plant import default_rate


@pytest.fixture
def emulated():
    server = PtyServer(Device(make_plant("p753"), name="p753"), baud=460800)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    client = GcsClient(server.tty, baud=460800, timeout_s=1.0)
    yield client
    client.close()


def test_client_and_emulator_speak_gcs(emulated):
    c = emulated
    assert "E-7xx emulated (p753)" in c.identify()
    assert c.query("SAI?") == ["1"] and c.error() == 0
    assert c.values("VMI?") == -20.0 and c.values("VMA?") == 120.0
    help_lines = c.query("HLP?")  # a multi-line answer: ' \n' ends all lines but the last
    assert len(help_lines) == 5 and help_lines[-1] == "end of help"
    c.command("SVO 1 0")
    c.command("SVA 1 60")
    time.sleep(0.05)  # the emulated stage moves in wall-clock time
    assert c.values("SVA?") == 60.0 and 5.0 < c.values("POS?") < 9.0
    with pytest.raises(GcsError, match="error 302"):
        c.command("SVA 1 500")  # beyond VMA?
    with pytest.raises(GcsError, match="servo off"):
        c.command("MOV 1 5")
    with pytest.raises(GcsError, match="unknown command"):
        c.command("FOO 1 2")
    with pytest.raises(GcsError, match="invalid axis"):
        c.command("SVA 2 10")
    c.command("SVO 1 1")  # the device's own servo holds a target
    c.command("MOV 1 4.0")
    time.sleep(0.2)
    assert abs(c.values("POS?") - 4.0) < 0.05 and c.query("ONT? 1") == ["1=1"]


def _raw_pty():
    master, slave = os.openpty()
    tty.setraw(slave)
    return master, slave, os.ttyname(slave)


def test_silence_partial_lines_and_garbage_are_typed_errors():
    master, slave, path = _raw_pty()
    c = GcsClient(path, timeout_s=0.2)
    with pytest.raises(LinkTimeout, match="no answer to 'POS\\? 1'"):
        c.values("POS?")
    os.write(master, b"1=5.0")  # no LF: the device stopped mid-line
    with pytest.raises(GarbledAnswer, match="partial line"):
        c.values("POS?")
    os.write(master, b"\nhello\n")
    c.port.reset_input_buffer()
    os.write(master, b"hello\n")
    with pytest.raises(GarbledAnswer, match="expected '1=value'"):
        c.values("POS?")
    os.close(master)
    with pytest.raises(DeviceLost):
        c.values("POS?")
    c.close()
    os.close(slave)


def test_default_rate_leaves_margin_on_the_wire():
    assert default_rate(115200) == 100.0 and default_rate(921600) == 1000.0


@pytest.fixture
def emulator(tmp_path):
    link = tmp_path / "pea0"
    proc = subprocess.Popen([sys.executable, "-m", "workbench", "rig", "emulate", "--plant",
                             "p753", "--link", str(link)], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, env={**os.environ, "PYTHONPATH": str(ROOT)})
    for _ in range(100):
        if link.exists():
            break
        time.sleep(0.05)
    yield proc, link
    proc.kill()
    proc.wait()


def _kill_device_during(emulator_proc, ws, *args):
    """Run ``workbench ARGS`` writing runs/cut.mcap; kill -9 the emulator 2 s after the log
    opens (as runs/cut.partial.mcap: it stays so, the session failed). Returns (exit code,
    stdout, stderr)."""
    run = subprocess.Popen([sys.executable, "-m", "workbench", *args, "--workspace", str(ws)],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                           env={**os.environ, "PYTHONPATH": str(ROOT)})
    for _ in range(400):
        if (ws / "runs" / "cut.partial.mcap").exists():
            break
        time.sleep(0.05)
    time.sleep(2)
    emulator_proc.send_signal(signal.SIGKILL)
    stdout, stderr = run.communicate(timeout=60)
    return run.returncode, stdout, stderr


def test_acquire_and_a_trial_through_the_link_and_device_loss(emulator, tmp_path):
    proc, link = emulator
    ws = tmp_path / "ws"
    out = run_cli("rig", "check", f"gcs:{link}", "--trips", "20", "--json")
    assert json.loads(out.stdout)["travel_um"][1] > 10
    run_cli("acquire", "--plant", f"gcs:{link}", "--excitation", "multisine", "--band", "0.5:20",
            "--duration", "1", "--settle", "0.2", "--seed", "1", "--out", "runs/a.mcap",
            "--workspace", ws)
    log = read_log(ws / "runs" / "a.mcap")
    frame = log.frame()
    assert log.session["rate_hz"] == 100.0 and frame.height == 121
    assert frame["round_trip_us"].to_numpy()[1:].min() > 500  # the link's time was spent
    assert frame["displacement"].max() > 5  # the stage moved
    # no model to tune on: a real stage gets a rule-based PI from its measured gain
    out = run_cli("trial", "--plant", f"gcs:{link}", "--controller", "pid", "--reference", "sine",
                  "--frequency", "1", "--amplitude", "2", "--offset", "6", "--duration", "0.5",
                  "--out", "runs/pid.mcap", "--json", "--workspace", ws)
    summary = json.loads(out.stdout)
    assert summary["status"] == "completed" and summary["rmse"] < 1.0
    assert summary["controller"]["tuning"]["method"].startswith("rule")
    code, stdout, _ = _kill_device_during(
        proc, ws, "trial", "--plant", f"gcs:{link}", "--controller", "pid", "--set", "kp=5",
        "--set", "ki=1000", "--reference", "sine", "--frequency", "1", "--amplitude", "4",
        "--offset", "6", "--duration", "30", "--out", "runs/cut.mcap")
    assert code == 3 and "DeviceLost" in stdout
    cut = read_log(ws / "runs" / "cut.partial.mcap")
    assert cut.complete and cut.end["status"] == "failed" and "DeviceLost" in cut.end["reason"]
    assert cut.frame().height > 50


def test_an_acquisition_whose_device_vanishes_keeps_every_sample_received(emulator, tmp_path):
    proc, link = emulator
    ws = tmp_path / "ws"
    code, _, stderr = _kill_device_during(
        proc, ws, "acquire", "--plant", f"gcs:{link}", "--excitation", "multisine", "--band",
        "0.5:20", "--duration", "30", "--out", "runs/cut.mcap")
    assert code == 1 and "link went away" in stderr  # a vanished device: a runtime failure
    log = read_log(ws / "runs" / "cut.partial.mcap")
    assert log.complete and log.end["status"] == "failed" and "DeviceLost" in log.end["error"]
    t = log.frame()["t_ns"].to_numpy()
    assert t.size > 100 and (t[-1] - t[0]) / 1e9 > 1.0  # blocks of 0.01 s: little is lost


def test_wave_generator_and_data_recorder(emulated):
    c = emulated
    c.command("SVO 1 0")
    wave = [10.0 + 80.0 * (i / 199) for i in range(200)]  # a ramp, 200 points
    c.upload_wave(1, wave, per_line=64)
    for cmd in ("WSL 1 1", "WGC 1 1", "WTR 0 10 0", "DRC 1 1 2", "DRC 2 1 16", "RTR 10",
                "WGO 1 1"):
        c.command(cmd)
    time.sleep(0.3)  # 200 points × 10 servo cycles at 10 kHz = 0.2 s
    assert c.query("WGO? 1") == ["1=0"]
    sample_time, rows = c.read_record([1, 2], 200, per_query=64)
    assert sample_time == pytest.approx(1e-3) and rows.shape == (200, 2)
    assert rows[:, 1] == pytest.approx(wave, abs=1e-5)  # the voltage played
    assert rows[-1, 0] > rows[0, 0] + 8  # the stage followed the ramp
    with pytest.raises(GcsError, match="error 302"):
        c.upload_wave(2, [500.0])
    c.command("WAV 3 X SIN_P 100 80 10 100 0 0")  # analytic segments too
    c.command("WAV 3 & LIN 100 -80 90 50 10 5")
    with pytest.raises(GcsError, match="error 54"):
        c.command("WAV 3 & RAMP 100")


def test_segments_follow_their_definition():
    from workbench.rigs.emulator import segment

    sine = segment("SIN_P", 100, 80, 10, 100, 0, 0)
    assert sine[0] == 10 and max(sine) == 90 and sine.index(90) == 50
    ramp = segment("LIN", 100, 80, 10, 50, 10, 5)
    assert ramp[:11] == [10] * 11 and ramp[60:] == [90] * 40


def test_a_record_answer_that_does_not_parse_is_refused():
    from workbench.rigs.gcs import parse_record

    header, rows = parse_record(["# DIM = 2", "# END_HEADER", "1 2", "3 4"])
    assert rows.tolist() == [[1, 2], [3, 4]]
    with pytest.raises(GarbledAnswer, match="END_HEADER"):
        parse_record(["# DIM = 2", "1 2"])
    with pytest.raises(GarbledAnswer, match="do not fill rows"):
        parse_record(["# DIM = 2", "# END_HEADER", "1 2 3"])


def test_device_paced_acquisition(emulator, tmp_path):
    _, link = emulator
    ws = tmp_path / "ws"
    run_cli("acquire", "--plant", f"gcs:{link}", "--device-paced", "--rate", "1000",
            "--excitation", "multisine", "--band", "1:100", "--duration", "0.5", "--settle",
            "0.2", "--seed", "3", "--out", "runs/dp.mcap", "--workspace", ws, timeout=120)
    log = read_log(ws / "runs" / "dp.mcap")
    frame = log.frame()
    assert log.session["rate_hz"] == 1000.0 and frame.height == 1 + 200 + 500
    assert log.session["plant"]["parameters"]["paced"] == "device"
    assert frame["displacement"].max() > 5
