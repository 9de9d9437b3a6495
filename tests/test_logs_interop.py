"""Every kind of session log — acquire, import, trial, replay, rig — decodes with plain protobuf
and mcap-protobuf-support, and to the same numbers the workbench reads; the Foxglove layout
plots fields that exist; Rerun's importer takes the logs; ``view --save`` replaces nothing
without --force."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time
import warnings

import numpy as np
import pytest
from conftest import ROOT
from google.protobuf import descriptor_pb2, descriptor_pool
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from workbench.logs import read_log

RERUN = shutil.which("rerun") or str(ROOT / ".venv" / "bin" / "rerun")
KINDS = ("acquire", "import", "trial", "replay", "rig")
PID = ("--controller", "pid", "--set", "kp=0.5", "--set", "ki=2000", "--set", "kd=0")


def wb(*args) -> int:
    """``workbench ARGS`` in this process (a subprocess would cost seconds of imports each)."""
    from workbench.cli import main

    term, show = signal.getsignal(signal.SIGTERM), warnings.showwarning
    try:
        return main([str(a) for a in args])
    finally:
        signal.signal(signal.SIGTERM, term)
        warnings.showwarning = show


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    ws = tmp_path_factory.mktemp("ws")
    w = ("--workspace", ws)
    link = ws / "pea0"  # an emulated rig in its own process: it answers in wall-clock time
    emulator = subprocess.Popen([sys.executable, "-m", "workbench", "rig", "emulate", "--plant",
                                 "p753", "--link", str(link)], stdout=subprocess.DEVNULL,
                                stderr=subprocess.STDOUT,
                                env={**os.environ, "PYTHONPATH": str(ROOT)})
    try:
        yield _make_logs(ws, w, link)
    finally:
        emulator.kill()
        emulator.wait()


def _make_logs(ws, w, link):
    assert wb("acquire", "--plant", "p753", "--excitation", "multisine", "--duration", "0.3",
              "--settle", "0.05", "--seed", "1", "--out", "runs/acquire.mcap", *w) == 0
    (ws / "x.csv").write_text("t_s,u_v,y_um\n0,0,0\n0.001,1,0.1\n0.002,2,0.2\n0.003,1,0.15\n")
    assert wb("import", ws / "x.csv", "--out", "runs/import.mcap", "--time", "t_s",
              "--command", "u_v", "--displacement", "y_um", *w) == 0
    assert wb("trial", "--plant", "p753", *PID, "--reference", "sine", "--frequency", "10",
              "--amplitude", "2", "--offset", "4", "--duration", "0.2", "--settle", "0.05",
              "--out", "runs/trial.mcap", *w) == 0
    assert wb("replay", "runs/trial.mcap", *PID, "--out", "runs/replay.mcap", *w) == 0
    for _ in range(600):
        if link.exists():
            break
        time.sleep(0.05)
    assert wb("acquire", "--plant", f"gcs:{link}", "--excitation", "multisine", "--band",
              "0.5:20", "--duration", "0.3", "--settle", "0.1", "--seed", "1",
              "--out", "runs/rig.mcap", *w) == 0
    return {k: ws / "runs" / f"{k}.mcap" for k in KINDS}


@pytest.mark.parametrize("kind", KINDS)
def test_every_schema_loads_and_every_message_decodes_without_the_workbench(logs, kind):
    path = logs[kind]
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        for schema in summary.schemas.values():
            assert schema.encoding == "protobuf"
            pool = descriptor_pool.DescriptorPool()
            for fd in descriptor_pb2.FileDescriptorSet.FromString(schema.data).file:
                pool.Add(fd)  # refuses ctl.cost-style names
        by_topic: dict[str, list] = {}
        for _, channel, _, message in reader.iter_decoded_messages():
            by_topic.setdefault(channel.topic, []).append(message)
    assert {c.topic for c in summary.channels.values()} == {"/samples", "/preview"}
    columns = json.loads(next(c for c in summary.channels.values() if c.topic == "/samples")
                         .metadata["workbench.columns"])
    frame = read_log(path).frame()
    assert [c["name"] for c in columns] == frame.columns
    for c in columns:  # the same numbers, bit for bit
        got = np.concatenate([np.asarray(getattr(m, c["field"])) for m in by_topic["/samples"]])
        assert np.array_equal(got, frame[c["name"]].to_numpy()), c["name"]
    span_s = (frame["t_ns"][-1] - frame["t_ns"][0]) * 1e-9
    assert abs(len(by_topic["/preview"]) - span_s * 100) <= 2  # one message per 10 ms


def test_the_foxglove_layout_plots_fields_the_logs_have(logs):
    layout = json.loads((ROOT / "docs" / "foxglove-layout.json").read_text())
    fields = set()
    for kind in ("acquire", "trial"):
        with open(logs[kind], "rb") as f:
            summary = make_reader(f).get_summary()
        channel = next(c for c in summary.channels.values() if c.topic == "/preview")
        fields |= set(json.loads(channel.metadata["workbench.fields"]))
    paths = [p["value"] for panel in layout["configById"].values() for p in panel["paths"]]
    assert paths and all(p.startswith("/preview.") for p in paths)
    missing = {p for p in paths if p.removeprefix("/preview.") not in fields}
    assert not missing, f"the layout plots fields no log has: {missing}"


def test_rerun_imports_a_trial_log_and_its_converter_gives_durations(logs, tmp_path):
    """Rerun's MCAP importer decodes both topics (ctl_* names included); its timelines are
    timestamps unless the converter is told otherwise (docs/log-format.md, Rerun)."""
    kinds = {}
    for timeline in ("timestamp", "duration"):
        out = tmp_path / f"{timeline}.rrd"
        subprocess.run([RERUN, "mcap", "convert", logs["trial"], "--timeline-type", timeline,
                        "-o", out], check=True, capture_output=True, timeout=120)
        text = subprocess.run([RERUN, "rrd", "print", "-vv", out], check=True, timeout=120,
                              capture_output=True, text=True).stdout
        assert "workbench.SampleBlock:message" in text and "workbench.Preview:message" in text
        assert "ctl_error" in text
        kinds[timeline] = {k for k in ("Timestamp(ns)", "Duration(ns)") if k in text}
    assert kinds == {"timestamp": {"Timestamp(ns)"}, "duration": {"Duration(ns)"}}


def test_view_save_replaces_nothing_without_force(logs, tmp_path, capsys):
    target = tmp_path / "notes.txt"
    target.write_text("precious")
    assert wb("view", logs["acquire"], "--save", target) == 2  # not .rrd
    rrd = tmp_path / "v.rrd"
    rrd.write_text("an older recording")
    assert wb("view", logs["acquire"], "--save", rrd) == 2
    assert "exists; choose another file or pass --force" in capsys.readouterr().err
    assert target.read_text() == "precious" and rrd.read_text() == "an older recording"
    assert wb("view", logs["acquire"], "--save", rrd, "--force") == 0
    assert rrd.read_bytes()[:4] != b"an o" and rrd.stat().st_size > 1000
    assert not (tmp_path / "v.partial.rrd").exists()
