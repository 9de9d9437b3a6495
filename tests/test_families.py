"""The other families train, save, load and evaluate end to end (tiny and fast), and behave
as their structure says."""

import json

import numpy as np
import pytest
from conftest import run_main as run_cli  # in this process: no command here needs its own

from workbench.models import artifacts
from workbench.workspace import Workspace


@pytest.fixture(scope="module")
def ws(tmp_path_factory):
    root = tmp_path_factory.mktemp("families")
    acq = ["acquire", "--plant", "p753", "--rate", "5000", "--workspace", root]
    run_cli(*acq, "--excitation", "sine", "--frequency", "1", "--amplitude", "40", "--offset",
            "50", "--duration", "3", "--seed", "1", "--out", "runs/hys.mcap")
    run_cli(*acq, "--excitation", "mixed-sines", "--band", "1:50", "--amplitude", "40",
            "--offset", "50", "--duration", "4", "--seed", "2", "--out", "runs/dyn.mcap")
    run_cli(*acq, "--excitation", "mixed-sines", "--band", "1:50", "--amplitude", "30",
            "--offset", "50", "--duration", "1", "--seed", "3", "--out", "runs/test.mcap")
    run_cli("acquire", "--plant", "passd", "--excitation", "mixed-sines", "--band", "1:20",
            "--amplitude", "50", "--offset", "50", "--duration", "4", "--seed", "4", "--out",
            "runs/passd.mcap", "--workspace", root)
    for name in ("hys", "dyn", "passd"):
        run_cli("datasets", "create", name, "--from", f"runs/{name}.mcap", "--workspace", root)
    return Workspace.resolve(root)


def _train_eval(ws, family, *options, log="runs/test.mcap", dataset="dyn"):
    run_cli("train", family, "--dataset", dataset, "--out", f"models/{family}", *options,
            "--workspace", ws.root, timeout=600)
    out = run_cli("evaluate", f"models/{family}", "--log", log, "--json", "--workspace", ws.root)
    return json.loads(out.stdout), artifacts.load(ws.models / family)


def test_multistep_predicts_its_horizon_in_one_pass(ws):
    # one-step NRMSE on the held-out record, measured: 0.00028 after 25 iterations, 0.00017
    # after 800 (62 s of CPU, 12 here); the bound is 35× the measured value
    result, model = _train_eval(ws, "multistep", "--horizon", "3", "--max-iter", "25")
    assert model.family == "multistep" and model.W2.shape[0] == 3
    assert result["one_step"]["nrmse"] < 0.01


def test_feedforward_maps_a_reference_to_commands(ws):
    # one-step NRMSE measured: 0.0060 after 60 iterations (2.6 s of CPU), 0.0061 after 800
    # (36 s); the bound is 5× that
    result, model = _train_eval(ws, "feedforward", "--max-iter", "60")
    assert model.config.roles == ("displacement", "command") and result["unit"] == "V"
    assert result["one_step"]["nrmse"] < 0.03


def test_cascade_uses_both_datasets(ws):
    result, model = _train_eval(ws, "cascade", "--hysteresis-dataset", "hys", "--max-iter", "20",
                                "--windows", "200")
    assert model.family == "cascade"
    assert model.artifact["hysteresis"]["config"]["form"] == "hysteretic"
    assert model.artifact["dynamic"]["config"]["form"] == "increment"
    # the free run on the held-out 1–50 Hz record, measured when written: RMSE 0.355 um, fit
    # 62.9 % (a constant output scores fit 0 %, RMSE ≈ 0.96 um); bounds at 1.5× that error
    free = result["free_run"]
    assert free["samples"] == 5000
    assert free["fit_percent"] > 45.0 and free["rmse"] < 0.53, free


def test_inverse_motion_pair_on_the_stick_slip_device(ws):
    result, model = _train_eval(ws, "inverse", "--max-iter", "20", "--windows", "200",
                                dataset="passd", log="runs/passd.mcap")
    assert model.config.roles == ("displacement", "end_effector")
    rows = np.array([[2.0, 2.0, 2.0, 1.0, 1.0]])  # r_ef, y_ef lags, y lags
    assert np.isfinite(model.stack_target(rows)).all()
    assert result["one_step"]["rmse"] < 0.05


def test_gru_inverse_model(ws):
    result, model = _train_eval(ws, "gru", "--inverse", "--hidden", "8", "--max-iter", "150",
                                "--window", "256", "--burn-in", "64")
    assert model.config.roles == ("displacement", "command")
    # the inverse run on the held-out record (command predicted from displacement), measured
    # when written: RMSE 4.12 V, fit 55.3 % (a constant scores fit 0 %, ≈ 9.2 V); bounds at 1.5×
    free = result["free_run"]
    assert result["unit"] == "V" and free["samples"] == 5000
    assert free["fit_percent"] > 33.0 and free["rmse"] < 6.2, free


def test_cascade_without_its_second_dataset_is_refused(ws):
    bad = run_cli("train", "cascade", "--dataset", "dyn", "--out", "models/c2", "--workspace",
                  ws.root, check=False)
    assert bad.returncode == 2 and "--hysteresis-dataset" in bad.stderr
    bad = run_cli("train", "inverse", "--dataset", "dyn", "--out", "models/i2", "--workspace",
                  ws.root, check=False)
    assert bad.returncode == 2 and "no column 'end_effector'" in bad.stderr


def _forward_model(ws) -> str:
    """A forward NARMAX (random weights, saved as training would): what feedforward refuses.
    Made here so this test does not depend on another having trained one."""
    from workbench.models.features import Scales
    from workbench.models.narmax import NarmaxConfig, NarmaxModel, initial_theta

    config = NarmaxConfig(hidden=3)
    model = NarmaxModel(config, Scales(60.0, 30.0, 0.5, 7.0, 3.5, 0.05), 5000.0,
                        initial_theta(config, seed=1))
    artifacts.save(model, ws.models / "forward", report={},
                   dataset={"id": "x@v1", "ranges": {"command": [0.0, 120.0],
                                                     "displacement": [0.0, 15.0]}})
    return "models/forward"


def test_the_inverse_gru_drives_an_open_loop_feedforward_trial(ws):
    if not (ws.models / "gru").exists():
        _train_eval(ws, "gru", "--inverse", "--hidden", "8", "--max-iter", "150", "--window",
                    "256", "--burn-in", "64")
    out = run_cli("trial", "--plant", "p753", "--rate", "5000", "--controller", "feedforward",
                  "--model", "models/gru", "--reference", "sine", "--frequency", "5",
                  "--amplitude", "4", "--offset", "6", "--duration", "0.5", "--seed", "1",
                  "--out", "runs/ff.mcap", "--json", "--workspace", ws.root)
    result = json.loads(out.stdout)
    # holding the rest command would leave r − y ≈ 6.6 um RMS; the inverse model follows
    assert result["status"] == "completed" and result["rmse"] < 3.0
    bad = run_cli("trial", "--plant", "p753", "--rate", "5000", "--controller", "feedforward",
                  "--model", _forward_model(ws), "--reference", "sine", "--frequency", "5",
                  "--amplitude", "4", "--offset", "6", "--duration", "0.1", "--out",
                  "runs/ff2.mcap", "--workspace", ws.root, check=False)
    assert bad.returncode == 2 and "inverse model" in bad.stderr
