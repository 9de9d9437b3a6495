"""Identification end to end on the p753 simulator, small and seeded."""

import json

import pytest
from conftest import P753_NARMAX, shared_workspace
from conftest import run_main as run_cli  # in this process: no command here needs its own

from workbench.errors import ConfigError
from workbench.training.run import TrainConfig, train
from workbench.workspace import Workspace


@pytest.fixture(scope="module")
def ws(tmp_path_factory):
    """Dataset id (runs/id.mcap) and the default NARMAX models/m, built once a session and
    shared with test_control.py (conftest), plus fresh records to judge on."""
    root = shared_workspace(tmp_path_factory, "ident", P753_NARMAX)
    for name, seed, duration, rate in (("test", 12, 1, 10000), ("slow", 12, 1, 5000)):
        run_cli("acquire", "--plant", "p753", "--excitation", "multisine", "--band", "1:200",
                "--duration", duration, "--rate", rate, "--seed", seed, "--out",
                f"runs/{name}.mcap", "--workspace", root)
    return Workspace.resolve(root)


def _evaluate(ws, model, log="runs/test.mcap"):
    out = run_cli("evaluate", model, "--log", log, "--json", "--workspace", ws.root)
    return json.loads(out.stdout)


def test_narmax_beats_arx_in_free_run(ws):
    # the NARMAX is conftest's P753_NARMAX (the default training). Free-run on the fresh 1 s
    # record, measured: NARMAX NRMSE 0.00042 (RMSE 0.0051 um), ARX 0.0561 (0.682 um); with
    # the 5 s record and 12 LM iterations this file trained before, NARMAX 0.00609 (0.074 um)
    train(TrainConfig("arx", "id", "models/a"), ws)
    narmax, arx = _evaluate(ws, "models/m"), _evaluate(ws, "models/a")
    assert {"rmse", "nrmse", "max"} <= set(narmax["free_run"]) and "rmse" in narmax["one_step"]
    assert narmax["free_run"]["nrmse"] < 0.01
    assert arx["free_run"]["rmse"] > 3 * narmax["free_run"]["rmse"]
    assert narmax["unit"] == "um" and narmax["trained_on"] == "id@v1"
    table = run_cli("evaluate", "models/m", "--log", "runs/test.mcap", "--workspace", ws.root)
    assert "free-run" in table.stdout and "multisine 1–200 Hz" in table.stdout


def test_bad_input_is_named(ws):
    with pytest.raises(ConfigError, match="longest segment"):
        train(TrainConfig("gru", "id", "models/long", {"window": 100_000}), ws)
    with pytest.raises(ConfigError, match="lags above 256"):
        train(TrainConfig("narmax", "id", "models/long", {"na": 40000, "nb": 2}), ws)
    with pytest.raises(ConfigError, match="not used by this family: --hidden"):
        train(TrainConfig("arx", "id", "models/x", {"hidden": 3}), ws)
    with pytest.raises(ConfigError, match="no dataset 'nope'"):
        train(TrainConfig("arx", "nope", "models/x"), ws)
    train(TrainConfig("arx", "id", "models/a2"), ws)
    bad = run_cli("evaluate", "models/a2", "--log", "runs/slow.mcap", "--workspace", ws.root,
                  check=False)
    assert bad.returncode == 2 and "sampled at 5000 Hz but the model was identified at 10000" \
        in bad.stderr
    exists = run_cli("train", "arx", "--dataset", "id", "--out", "models/a2", "--workspace",
                     ws.root, check=False)
    assert exists.returncode == 2 and "--force" in exists.stderr


def _backlash_csv(path, n, fs, seed, kind, noise):
    """A hysteretic SISO record in other units (N in, mm out) from another tool."""
    import numpy as np
    rng = np.random.default_rng(seed)
    t = np.arange(n) / fs
    if kind == "random":  # random-phase multisine, 0.1–20 Hz: smooth, rich, many reversals
        f = np.arange(1, 201) * 0.1
        x = np.sin(2 * np.pi * f[:, None] * t[None, :] + rng.uniform(0, 2 * np.pi, f.size)[:, None])
        u = x.sum(axis=0)
        u *= 8 / np.max(np.abs(u))
    else:
        u = 4 * np.sin(2 * np.pi * 0.9 * t) + 2 * np.sin(2 * np.pi * 3.7 * t)
    y, b = np.zeros(n), 0.0
    for k in range(1, n):
        b = min(max(b, u[k] - 0.5), u[k] + 0.5)
        y[k] = 0.9 * y[k - 1] + 0.1 * b
    y_mm = y * 1e-3 + noise * rng.normal(size=n) * 1e-3
    np.savetxt(path, np.column_stack([t, u, y_mm]), delimiter=",", header="time_s,drive_n,pos_mm",
               comments="", fmt="%.10g")


def test_an_imported_record_in_other_units_is_identified(tmp_path):
    """Acceptance: a CSV record (N -> mm, 750 Hz, noisy) is identified with free-run NRMSE
    <= 3 % on a fresh noise-free record of another excitation."""
    _backlash_csv(tmp_path / "train.csv", 15000, 750.0, 0, "random", noise=0.02)
    _backlash_csv(tmp_path / "test.csv", 3000, 750.0, 1, "sines", noise=0.0)
    for name in ("train", "test"):
        run_cli("import", tmp_path / f"{name}.csv", "--out", f"runs/{name}.mcap", "--time",
                "time_s", "--command", "drive_n", "--displacement", "pos_mm", "--workspace",
                tmp_path)
    run_cli("datasets", "create", "ext", "--from", "runs/train.mcap", "--workspace", tmp_path)
    # in this process the hang guard is pytest-timeout's 600 s (pyproject), not a speed bar:
    # 37 s on a loaded VM with two BLAS threads, 10–25 s of wall in the suite with one
    run_cli("train", "narmax", "--dataset", "ext", "--out", "models/ext", "--creep", "none",
            "--workspace", tmp_path)
    result = json.loads(run_cli("evaluate", "models/ext", "--log", "runs/test.mcap", "--json",
                                "--workspace", tmp_path).stdout)
    assert result["unit"] == "mm"
    assert result["free_run"]["nrmse"] <= 0.03
