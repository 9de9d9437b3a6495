"""Every bad input is refused by the real command line: the right exit code, one message that
names the culprit, no traceback, and every file that existed before byte-identical after (and no
new file left behind).

The cases are a table run in-process through `workbench.cli.main` against one fixture
workspace holding real files — a short acquisition log, a trial log, a dataset, an ARX model,
good and bad CSVs, damaged dataset versions, recipes — hashed before the module's first case
and checked after every one. Refusals take milliseconds; the fixture takes a few seconds.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from workbench.cli import main

ROOT = Path(__file__).resolve().parent.parent


def _csv(path: Path, rows: np.ndarray, header: str = "t_s,u_v,y_um") -> None:
    np.savetxt(path, rows, delimiter=",", header=header, comments="", fmt="%.12g")


def _record(n: int = 400) -> np.ndarray:
    t = np.arange(n) / 1000.0
    return np.column_stack([t, np.sin(2 * np.pi * 5 * t), 0.5 * np.sin(2 * np.pi * 5 * t)])


def _bad_files(ws: Path) -> None:
    data = ws / "data"
    data.mkdir()
    rows = _record()
    _csv(data / "ok.csv", rows)
    nan = rows.copy()
    nan[57, 1] = np.nan
    _csv(data / "nan.csv", nan)
    big = rows.copy()
    big[123, 2] = 1e305
    _csv(data / "big.csv", big)
    back = rows.copy()
    back[[200, 201], 0] = back[[201, 200], 0]
    _csv(data / "back.csv", back)
    far = rows.copy()
    far[300, 0] = 1e30
    _csv(data / "far.csv", far)
    ref = np.column_stack([np.arange(3000) / 10000.0, np.full(3000, 4.0)])
    ref[2, 1] = np.inf
    _csv(data / "ref_inf.csv", ref, header="t_s,reference")
    (data / "text.mcap").write_text("this is not a log\n")
    (data / "empty.mcap").write_bytes(b"")
    (data / "garbage.parquet").write_bytes(os.urandom(256))
    (data / "bad.toml").write_text("not [toml")
    (data / "unknown_key.toml").write_text('name = "x"\nsource = ["runs/a.mcap"]\n')
    (data / "ok.toml").write_text('[pipeline]\nname = "ok"\n[stage.acq]\nverb = "acquire"\n'
                                  'duration = 0.1\nsettle = 0\nseed = 1\nout = "runs/ok.mcap"\n')
    (data / "escape.toml").write_text(
        f'[pipeline]\nname = "escape"\n[stage.acq]\nverb = "acquire"\nduration = 0.1\n'
        f'settle = 0\nseed = 1\nout = "{ws.parent / "victim.txt"}"\n')
    (ws.parent / "victim.txt").write_text("precious\n")
    shutil.copy(ws / "runs" / "a.mcap", ws / "runs" / "a_copy.mcap")


def _damage(ws: Path) -> None:
    """tam@v1: its manifest's row count edited; tdat@v1: a data file with a byte appended."""
    m = ws / "datasets" / "tam" / "v1" / "manifest.json"
    doc = json.loads(m.read_text())
    doc["splits"]["train"]["rows"] += 1
    m.write_text(json.dumps(doc, indent=1))
    for part in (ws / "datasets" / "tdat" / "v1" / "data").rglob("*.parquet"):
        part.write_bytes(part.read_bytes() + b"x")
    crafted = ws / "models" / "crafted"
    shutil.copytree(ws / "models" / "arx", crafted)
    doc = json.loads((crafted / "model.json").read_text())
    doc["config"]["na"] = "three"
    (crafted / "model.json").write_text(json.dumps(doc))


def _craft_plugin_log(ws: Path) -> None:
    """runs/evil.mcap: the trial log with its session naming a plugin plant that sits in the
    workspace and leaves a marker when imported (issue 16, item 1)."""
    from mcap.reader import make_reader
    from mcap.writer import Writer

    (ws / "evil_plant.py").write_text(
        f"open({str(ws.parent / 'pwned')!r}, 'w').write('imported')\nclass Evil:\n    pass\n")
    with open(ws / "runs" / "t.mcap", "rb") as f:
        reader = make_reader(f)
        meta, summary = list(reader.iter_metadata()), reader.get_summary()
        messages = list(reader.iter_messages())
    with open(ws / "runs" / "evil.mcap", "wb") as out:
        w = Writer(out)
        w.start(profile="workbench", library="test")
        for m in meta:
            md = dict(m.metadata)
            if m.name == "workbench.session":
                s = json.loads(md["session"])
                s["plant"]["spec"], s["plant"]["args"] = "py:evil_plant:Evil", {}
                md["session"] = json.dumps(s)
            w.add_metadata(m.name, md)
        schemas = {i: w.register_schema(s.name, s.encoding, s.data)
                   for i, s in summary.schemas.items()}
        channels = {i: w.register_channel(c.topic, c.message_encoding, schemas[c.schema_id],
                                          c.metadata) for i, c in summary.channels.items()}
        for _, ch, msg in messages:
            w.add_message(channels[ch.id], log_time=msg.log_time, publish_time=msg.publish_time,
                          data=msg.data)
        w.finish()


def _snapshot(top: Path) -> dict[str, str]:
    return {str(p.relative_to(top)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(top.rglob("*")) if p.is_file() and "__pycache__" not in p.parts}


@pytest.fixture(scope="module")
def ws(tmp_path_factory):
    top = tmp_path_factory.mktemp("bad_input")
    ws = top / "ws"
    ws.mkdir()
    old = os.getcwd()
    os.chdir(ws)
    try:
        for argv in (
                ["acquire", "--duration", "0.5", "--settle", "0.1", "--seed", "1",
                 "--out", "runs/a.mcap"],
                ["trial", "--controller", "pid", "--set", "kp=0.5", "--set", "ki=2000",
                 "--set", "kd=0", "--reference", "sine", "--frequency", "10", "--amplitude",
                 "2", "--offset", "4", "--duration", "0.1", "--settle", "0.05", "--seed", "1",
                 "--out", "runs/t.mcap"],
                ["datasets", "create", "a", "--from", "runs/a.mcap"],
                ["datasets", "create", "tam", "--from", "runs/a.mcap", "--split", "0.6,0.2,0.2"],
                ["datasets", "create", "tdat", "--from", "runs/a.mcap", "--split", "0.5,0.25,0.25"],
                ["train", "arx", "--dataset", "a", "--out", "models/arx"]):
            assert main(argv + ["--workspace", str(ws)]) == 0, argv
    finally:
        os.chdir(old)
    _bad_files(ws)
    _damage(ws)
    _craft_plugin_log(ws)
    return ws


@pytest.fixture
def before(ws):
    return _snapshot(ws.parent)


M = "runs/new.mcap"  # an output no case may create
ACQ = ["acquire", "--duration", "0.1", "--out", M]
TRIAL = ["trial", "--controller", "pid", "--set", "kp=0.5", "--set", "ki=2000", "--set", "kd=0",
         "--duration", "0.05", "--out", M]
REPLAY = ["replay", "runs/t.mcap", "--controller", "pid", "--out", M]
CMP = ["compare", "--controllers", "pid", "--out-dir", "runs/cmp"]
IMPORT = ["--out", M, "--time", "t_s", "--command", "u_v", "--displacement", "y_um"]
TRAIN = ["train", "narmax", "--dataset", "a", "--out", "models/new"]

# (id, argv, exit code, a substring the message must contain)
CASES = [
    # -- the top level: verbs and typos --------------------------------------------------------
    ("no-verb", [], 2, "required: VERB"),
    ("verb-typo", ["acquir"], 2, "did you mean 'acquire'?"),
    ("top-option", ["--frobnicate", "plants", "list"], 2, "--frobnicate"),
    # -- acquire: values ------------------------------------------------------------------------
    ("amp-nan", ACQ + ["--amplitude", "nan"], 2, "--amplitude: must be a finite number"),
    ("amp-inf", ACQ + ["--amplitude", "inf"], 2, "--amplitude: must be a finite number"),
    ("offset-ninf", ACQ + ["--offset=-inf"], 2, "--offset: must be a finite number"),
    ("phase-nan", ACQ + ["--excitation", "sine", "--phase", "nan"], 2, "--phase"),
    ("freq-nan", ACQ + ["--excitation", "sine", "--frequency", "nan"], 2, "--frequency"),
    ("freq-nyquist", ACQ + ["--excitation", "sine", "--frequency", "9000"], 2, "Nyquist"),
    ("band-nan", ACQ + ["--band", "1:nan"], 2, "--band"),
    ("band-reversed", ACQ + ["--band", "50:1"], 2, "--band"),
    ("rate-huge", ACQ + ["--rate", "1e9"], 2, "--rate 1e+09 Hz is outside the 1…1e+06 Hz"),
    ("rate-tiny", ACQ + ["--rate", "0.5"], 2, "outside the 1…1e+06 Hz"),
    ("rate-zero", ACQ + ["--rate", "0"], 2, "--rate: must be a positive number"),
    ("duration-huge", ["acquire", "--duration", "1e9", "--out", M], 2,
     "--duration 1e+09 s at 10000 Hz is 1e+13 samples"),
    ("duration-nan", ["acquire", "--duration", "nan", "--out", M], 2, "--duration"),
    ("settle-negative", ACQ + ["--settle", "-1"], 2, "--settle: must be ≥ 0"),
    ("settle-huge", ACQ + ["--settle", "1e6"], 2, "--settle: must be at most 600 s"),
    ("seed-negative", ACQ + ["--seed", "-1"], 2, "seed must be in"),
    ("levels-huge", ACQ + ["--excitation", "staircase", "--levels", "100000"], 2, "--levels"),
    ("components-huge", ACQ + ["--excitation", "mixed-sines", "--components", "100000"], 2,
     "--components must be in 1…1000"),
    ("rms-and-amp", ACQ + ["--rms", "1", "--amplitude", "1"], 2, "not both"),
    ("rise-small", ACQ + ["--excitation", "sawtooth", "--rise", "0.2"], 2, "--rise"),
    ("hold-order", ACQ + ["--excitation", "aprbs", "--hold", "0.1", "--max-hold", "0.01"], 2,
     "--hold"),
    ("step-delay-nan", ACQ + ["--excitation", "step", "--delay", "nan"], 2, "--delay"),
    ("band-on-sine", ACQ + ["--excitation", "sine", "--band", "1:5"], 2,
     "--band does not apply to --excitation sine"),
    ("over-limit", ACQ + ["--excitation", "sine", "--amplitude", "80", "--offset", "50"], 2,
     "above p753's limit of 120 V"),
    ("exists", ["acquire", "--duration", "0.1", "--out", "runs/a.mcap"], 2, "--force"),
    ("option-typo", ACQ + ["--durationn", "1"], 2, "did you mean --duration?"),
    ("choice-typo", ACQ + ["--excitation", "sinus"], 2, "did you mean 'sine'?"),
    # -- acquire: plant parameters and specs ----------------------------------------------------
    ("payload-negative", ACQ + ["--plant-arg", "payload_g=-1"], 2, "mechanics.payload_g=-1.0"),
    ("lsb-negative", ACQ + ["--plant-arg", "lsb_nm=-1"], 2, "sensor.lsb_nm=-1.0"),
    ("resonance-zero", ACQ + ["--plant-arg", "resonance_hz=0"], 2,
     "mechanics.resonance_hz=0.0: must be a positive number"),
    ("sensor-rate-negative", ACQ + ["--plant-arg", "sensor.rate_hz=-5"], 2, "sensor.rate_hz=-5.0"),
    ("plant-arg-nan", ACQ + ["--plant-arg", "payload_g=nan"], 2, "--plant-arg 'payload_g=nan'"),
    ("plant-arg-inf", ACQ + ["--plant-arg", "payload_g=inf"], 2, "inf is not a finite number"),
    ("bouc-wen-unbounded", ACQ + ["--plant-arg", "gamma_per_v=-1"], 2, "β + γ must be ≥ 0"),
    ("sim-rate-huge", ACQ + ["--plant-arg", "sim_rate_hz=1e12"], 2,
     "sim_rate_hz=1000000000000.0: the integration grid must be"),
    ("range-empty", ACQ + ["--plant-arg", "command_min_v=200"], 2, "command_min_v=200"),
    ("delay-negative", ACQ + ["--plant-arg", "delay_periods=-1"], 2, "delay_periods=-1"),
    ("jitter-above-one", ACQ + ["--plant-arg", "jitter_probability=2"], 2, "jitter_probability"),
    ("stiffness-zero", ACQ + ["--plant-arg", "stiffness_n_per_um=0"], 2, "stiffness_n_per_um"),
    ("friction-static", ACQ + ["--plant", "passd", "--plant-arg", "static_mu=0.1"], 2,
     "static_mu=0.1"),
    ("plant-arg-unknown", ACQ + ["--plant-arg", "colour=red"], 2, "unknown parameter 'colour'"),
    ("plant-arg-syntax", ACQ + ["--plant-arg", "payload_g"], 2, "expected KEY=VALUE"),
    ("plugin-popen", ACQ + ["--plant", "py:subprocess:Popen", "--plant-arg",
                            "args=touch pwned-popen"], 2, "not a Plant class"),
    ("plugin-function", ACQ + ["--plant", "py:os:system"], 2, "not a class"),
    ("plugin-missing", ACQ + ["--plant", "py:no_such_module_xyz:X"], 2, "cannot import module"),
    ("plugin-syntax", ACQ + ["--plant", "py:onlymodule"], 2, "py:MODULE:CLASS"),
    ("plant-unknown", ACQ + ["--plant", "p999"], 2, "unknown plant 'p999'"),
    ("gcs-baud", ACQ + ["--plant", "gcs:/dev/null?baud=abc"], 2, "baud='abc' must be an integer"),
    ("gcs-rate", ACQ + ["--plant", "gcs:/dev/null?rate=nan"], 2, "rate='nan'"),
    ("gcs-axis", ACQ + ["--plant", "gcs:/dev/null?axis=1 2"], 2, "axis='1 2'"),
    ("gcs-port", ACQ + ["--plant", "gcs:?baud=9600"], 2, "name the port"),
    ("gcs-option", ACQ + ["--plant", "gcs:/dev/null?colour=red"], 2, "unknown option(s) colour"),
    ("gcs-too-fast", ACQ + ["--plant", "gcs:/dev/null?baud=9600", "--rate", "1000"], 2,
     "more steps than 9600 baud carries"),
    # -- import -----------------------------------------------------------------------------------
    ("import-nan", ["import", "data/nan.csv"] + IMPORT, 2, "row 57 (line 59"),
    ("import-huge", ["import", "data/big.csv"] + IMPORT, 2, "row 123 (line 125"),
    ("import-back", ["import", "data/back.csv"] + IMPORT, 2, "goes backwards"),
    ("import-far", ["import", "data/far.csv"] + IMPORT, 2, "nanosecond clock"),
    ("import-missing", ["import", "data/none.csv"] + IMPORT, 2, "none.csv: no such file"),
    ("import-column", ["import", "data/ok.csv", "--out", M, "--time", "t_s", "--command", "nope",
                       "--displacement", "y_um"], 2, "no column 'nope'"),
    ("import-rate", ["import", "data/ok.csv", "--out", M, "--rate", "1e12", "--command", "u_v",
                     "--displacement", "y_um"], 2, "--rate must be a positive number of Hz up to"),
    ("import-garbage", ["import", "data/garbage.parquet"] + IMPORT, 2, "cannot read as parquet"),
    ("import-time-unit", ["import", "data/ok.csv"] + IMPORT + ["--time-unit", "hours"], 2,
     "invalid choice: 'hours'"),
    ("import-exists", ["import", "data/ok.csv", "--out", "runs/a.mcap", "--time", "t_s",
                       "--command", "u_v", "--displacement", "y_um"], 2, "--force"),
    ("import-unit", ["import", "data/ok.csv"] + IMPORT + ["--unit", "u_v"], 2, "expected KEY=VALUE"),
    # -- datasets ---------------------------------------------------------------------------------
    ("ds-twice", ["datasets", "create", "d", "--from", "runs/a.mcap", "--from", "runs/a.mcap"], 2,
     "source runs/a.mcap is given twice"),
    ("ds-same-bytes", ["datasets", "create", "d", "--from", "runs/a.mcap", "--from",
                       "runs/a_copy.mcap"], 2, "has the same bytes as runs/a.mcap"),
    ("ds-missing", ["datasets", "create", "d", "--from", "runs/none.mcap"], 2, "no such session log"),
    ("ds-split-two", ["datasets", "create", "d", "--from", "runs/a.mcap", "--split", "0.5,0.5"], 2,
     "--split"),
    ("ds-split-nan", ["datasets", "create", "d", "--from", "runs/a.mcap", "--split",
                      "nan,0.5,0.5"], 2, "--split"),
    ("ds-segment-nan", ["datasets", "create", "d", "--from", "runs/a.mcap", "--segment", "nan:1"],
     2, "--segment nan:1"),
    ("ds-segment-order", ["datasets", "create", "d", "--from", "runs/a.mcap", "--segment", "5:1"],
     2, "--segment 5.0:1.0"),
    ("ds-name", ["datasets", "create", "a@b", "--from", "runs/a.mcap"], 2, "dataset name 'a@b'"),
    ("ds-resample", ["datasets", "create", "d", "--from", "runs/a.mcap", "--resample", "nan"], 2,
     "--resample"),
    ("ds-not-a-log", ["datasets", "create", "d", "--from", "data/text.mcap"], 2, "text.mcap"),
    ("ds-columns", ["datasets", "create", "d", "--from", "runs/a.mcap", "--columns", "command"], 2,
     "columns must include displacement"),
    ("ds-show-version", ["datasets", "show", "a@v9"], 2, "has no version v9; it has v1"),
    ("ds-show-syntax", ["datasets", "show", "a@x"], 2, "a version is written NAME@vN"),
    ("ds-verify-unknown", ["datasets", "verify", "zz"], 2, "no dataset 'zz'"),
    ("ds-build-missing", ["datasets", "build", "data/none.toml"], 2, "no such dataset spec"),
    ("ds-build-key", ["datasets", "build", "data/unknown_key.toml"], 2, "unknown key(s) source"),
    ("ds-build-toml", ["datasets", "build", "data/bad.toml"], 2, "invalid TOML"),
    ("ds-action-typo", ["datasets", "crate", "d"], 2, "did you mean 'create'?"),
    ("ds-option-typo", ["datasets", "create", "d", "--frm", "runs/a.mcap"], 2,
     "did you mean --from?"),
    ("ds-verify-manifest", ["datasets", "verify", "tam"], 1,
     "tam@v1: manifest.json changed since the build"),
    ("ds-verify-data", ["datasets", "verify", "tdat@v1"], 1, "changed (SHA-256 mismatch)"),
    ("ds-show-edited", ["datasets", "show", "tam@v1"], 2, "changed since the build"),
    ("ds-list-damaged", ["datasets", "list"], 0, "DAMAGED: its manifest is unreadable or changed"),
    # -- train ------------------------------------------------------------------------------------
    ("train-arx-lags", ["train", "arx", "--dataset", "a", "--na", "100000", "--out", "models/new"],
     2, "lags above 256 samples (na=100000"),
    ("train-max-iter", TRAIN + ["--max-iter", "0"], 2, "--max-iter: must be an integer ≥ 1"),
    ("train-hidden", TRAIN + ["--hidden", "0"], 2, "--hidden: must be an integer ≥ 1"),
    ("train-family", ["train", "narmx", "--dataset", "a", "--out", "models/new"], 2,
     "did you mean 'narmax'?"),
    ("train-dataset", ["train", "narmax", "--dataset", "zz", "--out", "models/new"], 2,
     "no dataset 'zz'"),
    ("train-exists", ["train", "arx", "--dataset", "a", "--out", "models/arx"], 2, "--force"),
    ("train-creep", TRAIN + ["--creep", "abc"], 2, "--creep 'abc'"),
    ("train-windows", TRAIN + ["--windows", "1"], 2, "--windows 1"),
    ("train-lr", TRAIN + ["--lr", "nan"], 2, "--lr"),
    ("train-l2", TRAIN + ["--l2", "-1"], 2, "--l2"),
    ("train-window", ["train", "gru", "--dataset", "a", "--window", "0", "--out", "models/new"], 2,
     "--window"),
    ("train-option-typo", TRAIN + ["--hiden", "3"], 2, "did you mean --hidden?"),
    ("train-cascade", ["train", "cascade", "--dataset", "a", "--out", "models/new"], 2,
     "--hysteresis-dataset"),
    ("train-unused", ["train", "arx", "--dataset", "a", "--horizon", "3", "--out", "models/new"], 2,
     "options not used by this family: --horizon"),
    ("train-edited-manifest", ["train", "arx", "--dataset", "tam", "--out", "models/new"], 2,
     "manifest.json: changed since the build"),
    ("train-edited-data", ["train", "arx", "--dataset", "tdat", "--out", "models/new"], 2,
     "changed since the build (CRC-32 mismatch"),
    # -- evaluate ---------------------------------------------------------------------------------
    ("eval-model", ["evaluate", "models/none", "--log", "runs/a.mcap"], 2, "no model.json"),
    ("eval-log", ["evaluate", "models/arx", "--log", "runs/none.mcap"], 2, "none.mcap: no such file"),
    ("eval-not-log", ["evaluate", "models/arx", "--log", "data/text.mcap"], 2,
     "text.mcap: not an MCAP session log"),
    ("eval-dataset", ["evaluate", "models/arx", "--dataset", "zz"], 2, "no dataset 'zz'"),
    ("eval-edited-data", ["evaluate", "models/arx", "--dataset", "tdat"], 2,
     "changed since the build"),
    ("eval-source", ["evaluate", "models/arx"], 2, "one of the arguments --log --dataset"),
    # -- trial ------------------------------------------------------------------------------------
    ("trial-amp-nan", TRIAL + ["--amplitude", "nan", "--offset", "4"], 2, "--amplitude"),
    ("trial-target-nan", TRIAL + ["--reference", "step", "--target", "nan"], 2, "--target"),
    ("trial-reference", TRIAL + ["--reference", "sinus"], 2, "unknown reference 'sinus'"),
    ("trial-set-nan", TRIAL + ["--set", "kp=nan"], 2, "--set 'kp=nan'"),
    ("trial-rate", TRIAL + ["--rate", "1e9", "--amplitude", "1", "--offset", "4"], 2,
     "outside the 1…1e+06 Hz"),
    ("trial-divergence", TRIAL + ["--divergence", "nan"], 2, "--divergence"),
    ("trial-settle", TRIAL + ["--settle", "1e9"], 2, "--settle"),
    ("trial-duration", ["trial", "--controller", "pid", "--set", "kp=0.5", "--set", "ki=2000",
                        "--set", "kd=0", "--amplitude", "1", "--offset", "4", "--duration", "1e9",
                        "--out", M], 2, "samples, more than"),
    ("trial-payload", TRIAL + ["--plant-arg", "payload_g=-1"], 2, "mechanics.payload_g=-1.0"),
    ("trial-nyquist", TRIAL + ["--frequency", "1e6", "--amplitude", "1", "--offset", "4"], 2,
     "Nyquist"),
    ("trial-no-model", ["trial", "--controller", "nmpc", "--amplitude", "1", "--offset", "4",
                        "--out", M], 2, "needs --model"),
    ("trial-file-inf", TRIAL + ["--reference", "file:data/ref_inf.csv"], 2, "row 4: reference"),
    ("trial-exists", TRIAL[:-1] + ["runs/t.mcap"], 2, "--force"),
    # -- replay -----------------------------------------------------------------------------------
    ("replay-missing", ["replay", "runs/none.mcap", "--controller", "pid", "--out", M], 2,
     "none.mcap: no such file"),
    ("replay-acquisition", ["replay", "runs/a.mcap", "--controller", "pid", "--out", M], 2,
     "replay takes a trial log"),
    ("replay-set-inf", REPLAY + ["--set", "kp=inf"], 2, "--set 'kp=inf'"),
    ("replay-plant-arg", REPLAY + ["--plant-arg", "x"], 2, "expected KEY=VALUE"),
    # -- compare ----------------------------------------------------------------------------------
    ("cmp-freq-nan", CMP + ["--references", "sine:nan"], 2, "--references 'sine:nan'"),
    ("cmp-freq-text", CMP + ["--references", "sine:fast"], 2, "frequencies must be numbers"),
    ("cmp-syntax", CMP + ["--references", "sine"], 2, "expected KIND:F1,F2"),
    ("cmp-controllers", ["compare", "--controllers", ",", "--references", "sine:1"], 2,
     "--controllers ','"),
    ("cmp-metrics", CMP + ["--references", "sine:1", "--metrics", "speed"], 2, "--metrics 'speed'"),
    ("cmp-amp", CMP + ["--references", "sine:1", "--amplitude", "nan"], 2, "--amplitude"),
    ("cmp-set", CMP + ["--references", "sine:1", "--set", "kp=1"], 2, "prefix the option"),
    # -- metrics, view, logs, plants --------------------------------------------------------------
    ("metrics-acquisition", ["metrics", "runs/a.mcap"], 2, "is not a trial log"),
    ("metrics-missing", ["metrics", "runs/none.mcap"], 2, "none.mcap: no such file"),
    ("metrics-not-log", ["metrics", "data/text.mcap"], 2, "not an MCAP session log"),
    ("view-missing", ["view", "runs/none.mcap", "--save", "runs/v.rrd"], 2, "no such file"),
    ("view-mixed", ["view", "models/arx", "runs/a.mcap", "--save", "runs/v.rrd"], 2, "not both"),
    ("view-dataset", ["view", "zz@v1", "--save", "runs/v.rrd"], 2, "no dataset 'zz'"),
    ("logs-missing", ["logs", "info", "runs/none.mcap"], 2, "none.mcap: no such file"),
    ("logs-not-log", ["logs", "info", "data/text.mcap"], 2, "not an MCAP session log"),
    ("logs-typo", ["logs", "inof", "runs/a.mcap"], 2, "did you mean 'info'?"),
    ("plants-unknown", ["plants", "show", "nope"], 2, "unknown preset 'nope'"),
    ("plants-typo", ["plants", "shw", "p753"], 2, "did you mean 'show'?"),
    # -- rig and run ------------------------------------------------------------------------------
    ("rig-baud", ["rig", "check", "gcs:/dev/null?baud=abc"], 2, "baud='abc'"),
    ("rig-timeout", ["rig", "check", "gcs:/dev/null?timeout=0"], 2, "timeout='0'"),
    ("rig-port", ["rig", "check", "gcs:"], 2, "name the port"),
    ("rig-trips", ["rig", "check", "gcs:/dev/null", "--trips", "0"], 2, "--trips"),
    ("rig-absent", ["rig", "check", "gcs:/nonexistent/tty"], 1, "cannot open /nonexistent/tty"),
    ("rig-emulate-baud", ["rig", "emulate", "--baud", "0"], 2, "--baud"),
    ("rig-emulate-plant", ["rig", "emulate", "--plant", "p999"], 2, "unknown plant 'p999'"),
    ("run-missing", ["run", "data/none.toml"], 2, "none.toml"),
    ("run-toml", ["run", "data/bad.toml"], 2, "not valid TOML"),
    ("run-set", ["run", "data/ok.toml", "--set", "novalue"], 2, "expected KEY=VALUE"),
    ("run-set-unknown", ["run", "data/ok.toml", "--set", "acq.durration=1"], 2,
     "has no option --durration"),
    # (id, argv, code, needle, note, a substring that must not appear)
    ("logs-empty-file", ["logs", "info", "data/empty.mcap"], 2, "empty.mcap: not an MCAP",
     "no empty parentheses", "()"),
    ("run-outside", ["run", "data/escape.toml"], 2, "victim.txt"),
    ("eval-crafted-model", ["evaluate", "models/crafted", "--log", "runs/a.mcap"], 2,
     "model.json"),
    ("replay-plugin-log", ["replay", "runs/evil.mcap", "--controller", "pid", "--set", "kp=0.5",
                           "--set", "ki=2000", "--set", "kd=0", "--out", M], 2, "evil.mcap"),
]



def _run(argv, ws, capsys, monkeypatch):
    monkeypatch.chdir(ws)
    monkeypatch.setenv("WORKBENCH_HOME", str(ws))
    monkeypatch.delenv("WORKBENCH_DEBUG", raising=False)
    capsys.readouterr()
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def _check(case, ws, before, capsys, monkeypatch):
    name, argv, code, needle = case[:4]
    got, out, err = _run(argv, ws, capsys, monkeypatch)
    text = out + err
    assert "Traceback" not in text, text
    forbidden = case[5] if len(case) > 5 else None
    assert forbidden is None or forbidden not in text, f"{name}: {forbidden!r} in:\n{text}"
    assert needle in text, f"{name}: {needle!r} not in:\n{text}"
    assert got == code, f"{name}: exit {got}, expected {code}:\n{text}"
    lines = [line for line in err.splitlines() if line.startswith(("error:", "workbench"))]
    assert len(lines) == (1 if code == 2 else len(lines[:1])), f"{name}: not one error line:\n{err}"
    after = _snapshot(ws.parent)
    assert sorted(set(after) - set(before)) == [], f"{name} left new files"
    changed = [p for p in before if after.get(p) != before[p]]
    assert changed == [], f"{name} changed or removed {changed}"


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_bad_input_is_refused_by_name_and_leaves_every_file_alone(case, ws, before, capsys,
                                                                   monkeypatch):
    _check(case, ws, before, capsys, monkeypatch)
    assert not (ws.parent / "pwned").exists()  # a crafted log, recipe or model ran no code


def test_the_table_covers_every_verb():
    verbs = {c[1][0] for c in CASES if c[1] and not c[1][0].startswith("-")}
    assert verbs >= {"acquire", "import", "datasets", "train", "evaluate", "trial", "replay",
                     "compare", "metrics", "view", "logs", "plants", "rig", "run"}
    assert len(CASES) >= 80


def test_an_unexpected_error_is_one_line_naming_where_exit_1(ws, capsys, monkeypatch):
    import workbench.cli.plants as plants

    def broken(args):
        return {}["no such key"]

    monkeypatch.setattr(plants, "run_list", broken)  # `add` reads it when the parser is built
    code, out, err = _run(["plants", "list"], ws, capsys, monkeypatch)
    assert code == 1 and "Traceback" not in err and err.count("\n") == 1, err
    assert "unexpected KeyError: 'no such key' (at workbench/cli/__init__.py:" in err
    assert "WORKBENCH_DEBUG=1" in err
    monkeypatch.setenv("WORKBENCH_DEBUG", "1")
    with pytest.raises(KeyError):
        main(["plants", "list"])
    monkeypatch.delenv("WORKBENCH_DEBUG")
    with pytest.raises(KeyError):
        main(["--debug", "plants", "list"])


def test_os_errors_name_the_file_and_memory_errors_say_ask_for_less():
    from workbench.cli.failure import describe_unexpected

    msg, code = describe_unexpected(PermissionError(13, "Permission denied", "/x/y.mcap"), "E")
    assert code == 1 and "/x/y.mcap: Permission denied" in msg
    msg, code = describe_unexpected(FileNotFoundError(2, "No such file or directory", "/a"), "E")
    assert code == 2 and "/a" in msg
    msg, code = describe_unexpected(MemoryError(), "E")
    assert code == 1 and "ask for less" in msg


@pytest.mark.parametrize("argv,code,needle", [
    (["acquire", "--amplitude", "nan", "--out", "x.mcap"], 2, "--amplitude: must be a finite"),
    (["datasets", "crate", "x"], 2, "did you mean 'create'?"),
])
def test_the_console_script_exits_with_the_code_and_one_message(tmp_path, argv, code, needle):
    proc = subprocess.run([sys.executable, "-m", "workbench", *argv], cwd=tmp_path,
                          capture_output=True, text=True, timeout=120,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert proc.returncode == code and needle in proc.stderr and "Traceback" not in proc.stderr
    assert list(tmp_path.iterdir()) == []
