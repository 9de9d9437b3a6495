"""The stick–slip controller of `004_…` on the passd simulator: sawtooth steps far beyond the
stack's 12 um, then sub-steps to the target, with the end-effector as the tracked output."""

import json

import numpy as np
import pytest
from conftest import run_main as run_cli  # in this process: no command here needs its own

from workbench.logs import read_log


def _trial(tmp_path, *args, check=True):
    proc = run_cli("trial", "--plant", "passd", "--controller", "passd", "--duration", "6",
                   "--seed", "1", "--out", "runs/p.mcap", "--force", "--json", *args,
                   "--workspace", tmp_path, check=check)
    return json.loads(proc.stdout) if check else proc


@pytest.mark.parametrize("target", [30, 40, -20])
def test_positions_the_end_effector_far_beyond_the_stroke(tmp_path, target):
    result = _trial(tmp_path, "--reference", "step", "--target", str(target))
    assert result["status"] == "completed"
    assert abs(result["final_error"]) < 0.05  # 004_…: < 0.05 um at 30 and 40 um
    frame = read_log(tmp_path / "runs" / "p.mcap").frame()
    phase = frame["ctl.phase"].to_numpy()
    assert (phase == 1).any() and phase[-1] == 2  # stepped, then sub-stepped
    stack = frame["displacement"].to_numpy()
    assert np.ptp(stack) < 13  # the stack never left its own stroke …
    ee = frame["end_effector"].to_numpy()
    assert abs(ee[-1] - target) < 0.05  # … while the end-effector went far beyond it
    rel = np.diff(frame["ctl.relative"].to_numpy()[phase == 1])
    assert np.abs(rel).max() > 3  # slips show as jumps in the relative motion
    log = read_log(tmp_path / "runs" / "p.mcap")
    assert log.session["tracks"] == "end_effector"


def test_a_step_within_the_stroke_is_sub_stepped_without_overshoot(tmp_path):
    result = _trial(tmp_path, "--reference", "step", "--target", "7")
    assert abs(result["final_error"]) < 0.05
    frame = read_log(tmp_path / "runs" / "p.mcap").frame()
    assert (frame["ctl.phase"].to_numpy()[1:] == 2).all()  # no sawtooth needed
    assert frame["end_effector"].to_numpy().max() < 7.1  # small overshoot (004_… Fig.)


def test_passd_on_a_stage_without_an_end_effector_is_refused(tmp_path):
    bad = run_cli("trial", "--plant", "p753", "--controller", "passd", "--reference", "step",
                  "--target", "5", "--duration", "0.5", "--out", "runs/x.mcap", "--workspace",
                  tmp_path, check=False)
    assert bad.returncode == 2 and "end_effector" in bad.stderr


def test_the_recording_scores_the_end_effector_and_shows_the_slips(tmp_path):
    from test_viz import _series, _store

    _trial(tmp_path, "--reference", "step", "--target", "20")
    run_cli("view", "runs/p.mcap", "--save", "runs/p.rrd", "--workspace", tmp_path)
    store = _store(tmp_path / "runs" / "p.rrd")
    assert {"/signals/end_effector", "/signals/displacement", "/controller/relative",
            "/controller/phase"} <= set(store.schema().entity_paths())
    frame = read_log(tmp_path / "runs" / "p.mcap").frame()
    err = _series(store, "/derived/error")
    np.testing.assert_allclose(err, (frame["reference"] - frame["end_effector"]).to_numpy())
