"""Rerun recordings read back with rerun's own reader: entity paths, sample counts, values."""

import numpy as np
import pytest
import rerun.chunk as rc
from conftest import run_main as run_cli  # in this process: no command here needs its own

from workbench.logs import read_log

SCALARS = ":Scalars:scalars"


def _store(path):
    return rc.RrdReader(str(path)).store().stream().collect()


def _series(store, entity, index="sample"):
    col = f"{entity}{SCALARS}"
    df = store.reader(index=index, contents=entity).to_pandas()
    df = df[df[col].notna()].sort_values(index)
    return np.concatenate(df[col].to_numpy())


@pytest.fixture(scope="module")
def ws(tmp_path_factory):
    root = tmp_path_factory.mktemp("viz")
    run_cli("trial", "--plant", "p753", "--controller", "pid", "--set", "kp=5", "--set",
            "ki=20000", "--reference", "sine", "--frequency", "20", "--amplitude", "4",
            "--offset", "4", "--duration", "0.2", "--seed", "1", "--out", "runs/pid.mcap",
            "--workspace", root)
    run_cli("acquire", "--plant", "p753", "--excitation", "multisine", "--duration", "0.5",
            "--seed", "2", "--out", "runs/acq.mcap", "--viewer", "save=runs/live.rrd",
            "--workspace", root)
    run_cli("datasets", "create", "acq", "--from", "runs/acq.mcap", "--workspace", root)
    run_cli("train", "narmax", "--dataset", "acq", "--out", "models/m", "--hidden", "3",
            "--windows", "200", "--max-iter", "5", "--viewer", "save=runs/train.rrd",
            "--workspace", root, timeout=300)
    return root


def test_a_trial_log_becomes_a_recording_with_every_sample(ws):
    run_cli("view", "runs/pid.mcap", "--save", "runs/pid.rrd", "--workspace", ws)
    store = _store(ws / "runs" / "pid.rrd")
    paths = set(store.schema().entity_paths())
    assert {"/signals/command", "/signals/displacement", "/signals/reference",
            "/derived/error", "/controller/integral", "/loop/hysteresis",
            "/metadata"} <= paths
    frame = read_log(ws / "runs" / "pid.mcap").frame()
    y = _series(store, "/signals/displacement")
    np.testing.assert_array_equal(y, frame["displacement"].to_numpy())
    err = _series(store, "/derived/error")
    np.testing.assert_allclose(err, (frame["reference"] - frame["displacement"]).to_numpy())
    t = store.reader(index="time", contents="/signals/command").to_pandas()["time"]
    assert t.iloc[-1] - t.iloc[0] == np.timedelta64(int(frame["t_ns"][-1]), "ns")
    text = store.reader(index="time", contents="/metadata").to_pandas()
    assert "trial" in text["/metadata:TextDocument:text"].dropna().iloc[0][0]
    assert rc.RrdReader(str(ws / "runs" / "pid.rrd")).blueprints()  # a default layout ships


def test_several_logs_side_by_side_and_a_live_acquisition(ws):
    run_cli("view", "runs/pid.mcap", "runs/acq.mcap", "--save", "runs/both.rrd",
            "--workspace", ws)
    paths = set(_store(ws / "runs" / "both.rrd").schema().entity_paths())
    assert {"/logs/pid/signals/displacement", "/logs/acq/signals/displacement"} <= paths
    live = _store(ws / "runs" / "live.rrd")
    logged = read_log(ws / "runs" / "acq.mcap").frame()["displacement"].to_numpy()
    np.testing.assert_array_equal(_series(live, "/signals/displacement"), logged)


def test_a_bad_viewer_is_refused_before_any_work(ws):
    bad = run_cli("acquire", "--plant", "p753", "--duration", "0.1", "--out", "runs/x.mcap",
                  "--viewer", "save=x.txt", "--workspace", ws, check=False)
    assert bad.returncode == 2 and "must end in .rrd" in bad.stderr
    assert not (ws / "runs" / "x.mcap").exists()


def test_a_model_and_a_dataset_version_in_rerun(ws):
    run_cli("view", "models/m", "--save", "runs/model.rrd", "--workspace", ws)
    store = _store(ws / "runs" / "model.rrd")
    assert {"/model/output/measured", "/model/output/free_run", "/model/output/one_step",
            "/model/error/free_run", "/training/train",
            "/training/validation"} <= set(store.schema().entity_paths())
    measured = _series(store, "/model/output/measured", index="time")
    free = _series(store, "/model/output/free_run", index="time")
    assert measured.size == free.size > 100
    np.testing.assert_allclose(_series(store, "/model/error/free_run", index="time"),
                               free - measured)
    history = __import__("json").loads((ws / "models" / "m" / "report.json").read_text())[
        "history"]
    train = store.reader(index="iteration", contents="/training/train").to_pandas()
    assert len(train) == len(history) > 0
    live = _store(ws / "runs" / "train.rrd")  # the same curves, streamed while training
    assert len(live.reader(index="iteration", contents="/training/train").to_pandas()) == \
        len(history)
    run_cli("view", "acq@v1", "--save", "runs/ds.rrd", "--workspace", ws)
    paths = set(_store(ws / "runs" / "ds.rrd").schema().entity_paths())
    assert {"/splits/train/0/signals/displacement", "/splits/val/0/signals/command",
            "/metadata"} <= paths
    assert not any(p.endswith("/signals/segment") for p in paths)
