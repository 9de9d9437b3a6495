"""Identification end to end on the p753 simulator, small and seeded."""

import json

import pytest
from conftest import run_cli

from workbench.datasets import BuildConfig, create
from workbench.errors import ConfigError
from workbench.training.run import TrainConfig, train
from workbench.workspace import Workspace


@pytest.fixture(scope="module")
def ws(tmp_path_factory):
    root = tmp_path_factory.mktemp("ident")
    for name, seed, duration, rate in (("train", 11, 5, 10000), ("test", 12, 1, 10000),
                                       ("slow", 12, 1, 5000)):
        run_cli("acquire", "--plant", "p753", "--excitation", "multisine", "--band", "1:200",
                "--duration", duration, "--rate", rate, "--seed", seed, "--out",
                f"runs/{name}.mcap", "--workspace", root)
    ws = Workspace.resolve(root)
    create(BuildConfig(name="id", sources=("runs/train.mcap",)), ws)
    return ws


def _evaluate(ws, model, log="runs/test.mcap"):
    out = run_cli("evaluate", model, "--log", log, "--json", "--workspace", ws.root)
    return json.loads(out.stdout)


def test_narmax_beats_arx_in_free_run(ws):
    # free-run NRMSE measured: 0.00609 after 12 iterations a stage (21 s of CPU), the same
    # 0.00609 after 40 (68 s); ARX 0.0558 (RMSE 0.678 um against 0.074)
    train(TrainConfig("narmax", "id", "models/n", {"hidden": 8, "windows": (200, 2000),
                                                   "max_iter": 12}), ws)
    train(TrainConfig("arx", "id", "models/a"), ws)
    narmax, arx = _evaluate(ws, "models/n"), _evaluate(ws, "models/a")
    assert {"rmse", "nrmse", "max"} <= set(narmax["free_run"]) and "rmse" in narmax["one_step"]
    assert narmax["free_run"]["nrmse"] < 0.01
    assert arx["free_run"]["rmse"] > 3 * narmax["free_run"]["rmse"]
    assert narmax["unit"] == "um" and narmax["trained_on"] == "id@v1"
    table = run_cli("evaluate", "models/n", "--log", "runs/test.mcap", "--workspace", ws.root)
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
    # a hang guard, not a speed bar: 37 s on a loaded VM, 129 s (over the default 120) on one
    # loaded twice as much
    run_cli("train", "narmax", "--dataset", "ext", "--out", "models/ext", "--creep", "none",
            "--workspace", tmp_path, timeout=600)
    result = json.loads(run_cli("evaluate", "models/ext", "--log", "runs/test.mcap", "--json",
                                "--workspace", tmp_path).stdout)
    assert result["unit"] == "mm"
    assert result["free_run"]["nrmse"] <= 0.03
