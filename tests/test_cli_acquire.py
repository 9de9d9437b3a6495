"""`workbench acquire` and `workbench logs info` as a user runs them."""

import json
import signal
import subprocess
import time

import numpy as np
import pytest
from conftest import ROOT, doc_blocks, workbench_cmd
from conftest import run_cli as run_process  # a process of its own: a plugin found from its cwd
from conftest import run_main as run_cli  # in this process (the signals below get their own)

from workbench.logs import partial_path, read_log
from workbench.plants import PRESETS


@pytest.mark.parametrize("plant", list(PRESETS))
def test_acquire_every_preset_and_read_it_back(plant, tmp_path):
    out = tmp_path / f"{plant}.mcap"
    run_cli("acquire", "--plant", plant, "--excitation", "multisine", "--duration", "0.5",
            "--rate", "10000", "--seed", "3", "--out", out)
    info = json.loads(run_cli("logs", "info", out, "--json").stdout)
    samples = info["topics"]["/samples"]
    assert info["complete"] and info["status"] == "completed"
    # the rest state, 1 s of settling (the default), then the excitation
    assert samples["samples"] == 1 + 10_000 + 5000 and samples["rate_hz"] == pytest.approx(10000)
    assert info["session"]["phases_ns"]["excitation"] == [10_001 * 100_000, 15_000 * 100_000]
    assert info["session"]["plant"]["spec"] == plant and info["session"]["seed"] == 3
    assert info["session"]["software"]["workbench"]
    assert info["attachments"] == ["config.json"]
    names = [c["name"] for c in samples["columns"]]
    assert names[:4] == ["t_ns", "command", "displacement", "true_displacement"]
    if plant == "passd":
        assert "end_effector" in names


def test_same_seed_same_log_contents(tmp_path):
    for name in ("a", "b"):
        run_cli("acquire", "--plant", "selfsensing250", "--excitation", "aprbs",
                "--duration", "2", "--seed", "9", "--out", tmp_path / f"{name}.mcap")
    a, b = (read_log(tmp_path / f"{n}.mcap").frame() for n in "ab")
    assert a.equals(b)


def test_human_summary_and_help():
    proc = run_cli("acquire", "--help")
    assert "multisine" in proc.stdout and "--plant-arg" in proc.stdout
    assert "p753" in run_cli("plants", "list").stdout
    assert "5.6 kHz" in run_cli("plants", "show", "p753").stdout


def test_plugin_from_the_docs_runs_through_the_cli(tmp_path):
    source = next(b for b in doc_blocks("plants.md") if "class BacklashLag" in b)
    (tmp_path / "my_plant.py").write_text(source)
    run_process("acquire", "--plant", "py:my_plant:BacklashLag", "--plant-arg", "tau_s=0.005",
                "--excitation", "triangle", "--frequency", "2", "--duration", "1",
                "--out", "mine.mcap", cwd=tmp_path)
    log = read_log(tmp_path / "mine.mcap")
    assert log.frame().height == 1 + 5000 + 5000  # rest, settling, excitation at 5 kHz
    assert log.session["plant"]["args"] == {"tau_s": 0.005}


BAD_INPUT = [
    (["--plant", "p999"], "unknown plant 'p999'"),
    (["--plant", "py:os:getcwd"], "os.getcwd is a builtin_function_or_method, not a class"),
    (["--excitation", "sine", "--amplitude", "80", "--offset", "50"],
     "reaches 130 V, 10 V above p753's limit of 120 V"),
    (["--excitation", "sine", "--band", "1:5"], "--band does not apply to --excitation sine"),
    (["--duration", "0"], "must be a positive number"),
    (["--duration", "-3"], "must be a positive number"),
    (["--rate", "0"], "must be a positive number"),
    (["--plant-arg", "payload_g"], "expected KEY=VALUE"),
    (["--plant-arg", "colour=red"], "unknown parameter 'colour'"),
    (["--excitation", "multisine", "--band", "1:9000", "--rate", "10000"], "Nyquist"),
]


@pytest.mark.parametrize("args,message", BAD_INPUT)
def test_bad_input_is_one_clear_line_and_leaves_no_file(args, message, tmp_path):
    out = tmp_path / "x.mcap"
    proc = run_cli("acquire", *args, "--duration" if "--duration" not in args else "--seed",
                   "0.1" if "--duration" not in args else "1", "--out", out, check=False)
    assert proc.returncode != 0
    assert message in proc.stderr, proc.stderr
    assert "Traceback" not in proc.stderr
    assert not out.exists()


def test_existing_output_is_refused_unless_forced(tmp_path):
    out = tmp_path / "x.mcap"
    run_cli("acquire", "--duration", "0.1", "--seed", "1", "--out", out)
    before = out.read_bytes()
    proc = run_cli("acquire", "--duration", "0.1", "--seed", "2", "--out", out, check=False)
    assert proc.returncode == 2 and "--force" in proc.stderr and out.read_bytes() == before
    run_cli("acquire", "--duration", "0.1", "--seed", "2", "--out", out, "--force")
    assert out.read_bytes() != before


def test_unwritable_output(tmp_path):
    (tmp_path / "afile").write_text("")
    proc = run_cli("acquire", "--duration", "0.1", "--out", tmp_path / "afile" / "x.mcap",
                   check=False)
    assert proc.returncode == 1 and "cannot create the directory" in proc.stderr  # runtime


def _start_realtime(out):
    return subprocess.Popen(workbench_cmd("acquire", "--duration", "60", "--realtime",
                                          "--seed", "1", "--out", out),
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_for_data(out, seconds=90.0):  # a start under load can take 20 s
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if out.exists() and out.stat().st_size > 200_000:
            return
        time.sleep(0.1)
    raise AssertionError("no data written")


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_ctrl_c_and_sigterm_finish_the_log(sig, tmp_path):
    out = tmp_path / "rt.mcap"
    proc = _start_realtime(out)
    _wait_for_data(partial_path(out))  # a log is NAME.partial.mcap until it succeeds
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 130 and "interrupted" in err and "rt.partial.mcap" in err
    assert not out.exists()
    log = read_log(partial_path(out))
    assert log.complete and log.end["status"] == "interrupted"
    assert 5_000 < log.frame().height < 600_000


def test_kill_9_leaves_a_readable_log(tmp_path):
    out = partial_path(tmp_path / "crash.mcap")
    proc = _start_realtime(tmp_path / "crash.mcap")
    _wait_for_data(out)
    time.sleep(1.5)  # at least one wall-clock flush after the first data
    proc.kill()
    proc.wait(timeout=10)
    info = run_cli("logs", "info", out, "--json")
    d = json.loads(info.stdout)
    assert not d["complete"] and d["topics"]["/samples"]["samples"] > 10_000
    assert "recovered" in info.stderr and "warning" in info.stderr


def test_logs_start_at_rest_and_settle_smoothly(tmp_path):
    out = tmp_path / "s.mcap"
    run_cli("acquire", "--excitation", "step", "--offset", "30", "--amplitude", "60",
            "--duration", "1", "--settle", "2", "--seed", "0", "--out", out)
    log = read_log(out)
    df = log.frame()
    assert log.session["settle_s"] == 2.0
    assert df["t_ns"][0] == 0 and df["command"][0] == 0.0  # the rest state
    start = log.session["phases_ns"]["excitation"][0]
    assert start == 2_000_100_000
    u = df["command"].to_numpy()
    k = int(np.searchsorted(df["t_ns"].to_numpy(), start))
    assert np.all(np.abs(np.diff(u[:k])) < 0.1)  # a ramp, no jump
    assert np.all(u[5000:k] == 30.0)
    # settled: the stack no longer rings from the ramp when the excitation starts
    y = df["true_displacement"].to_numpy()[k - 1000:k]
    assert np.ptp(y) < 0.05
