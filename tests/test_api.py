"""The public Python API (workbench.api, docs/api.md): each function the CLI verb's stage,
the same errors, and an ``import workbench`` that pulls in nothing heavy."""

import json
import subprocess
import sys

import numpy as np
import pytest

import workbench as wb
from workbench.cli import main
from workbench.errors import ConfigError, OutputExistsError, WorkbenchError


@pytest.fixture(scope="module")
def flow(tmp_path_factory):
    """A tiny end-to-end in-process: acquire 0.5 s, a dataset, a 3-neuron NARMAX, a trial."""
    ws = tmp_path_factory.mktemp("api")
    acq = wb.acquire("runs/a.mcap", plant="p753", excitation="multisine", duration_s=0.5,
                     rate_hz=10000, seed=7, settle_s=0.05, band_hz=(1.0, 200.0), workspace=ws)
    ds = wb.create_dataset("io", ["runs/a.mcap"], workspace=ws)
    trained = wb.train("narmax", "io", "models/n", hidden=3, max_iter=3, windows=(200,),
                       creep_taus_s=(), workspace=ws)
    tr = wb.trial("runs/t.mcap", controller="pid", plant="p753", model="models/n",
                  reference="sine", frequency_hz=10, amplitude_um=2, offset_um=4,
                  duration_s=0.1, settle_s=0.02, seed=3, options={"kp": 0.5, "ki": 2000,
                                                                  "kd": 0}, workspace=ws)
    return ws, acq, ds, trained, tr


def test_the_api_runs_the_stages_end_to_end(flow):
    ws, acq, ds, trained, tr = flow
    assert acq.path == ws / "runs" / "a.mcap" and acq.path.exists()
    assert acq.samples > acq.excitation_samples == 5000  # rest and settling logged too
    assert ds.ref.id == "io@v1" and ds.created
    assert trained["family"] == "narmax" and trained["report"]["stages"]
    model = wb.load_model("models/n", workspace=ws)
    assert model.family == "narmax" and model.config.hidden == 3
    log = wb.read_log("runs/a.mcap", workspace=ws)
    frame = log.frame()
    y = model.simulate(frame["command"].to_numpy(), y_init=frame["displacement"].to_numpy())
    assert y.shape == (frame.height,) and np.all(np.isfinite(y))
    assert tr.status == "completed" and tr.path.exists()
    assert np.isfinite(tr.metrics["rmse"]) and tr.tracking_samples == 1000


def test_the_api_and_the_cli_make_the_same_dataset(flow, capsys):
    """The same stage: identical inputs through the CLI find the API's version."""
    ws = flow[0]
    again = wb.create_dataset("io", ["runs/a.mcap"], workspace=ws)
    assert again.ref.id == "io@v1" and not again.created
    assert main(["datasets", "create", "io", "--from", "runs/a.mcap", "--json",
                 "--workspace", str(ws)]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["id"] == "io@v1" and printed["created"] is False


def test_replay_and_compare_through_the_api(flow):
    ws = flow[0]
    r = wb.replay("runs/t.mcap", "runs/r.mcap", controller="pid",
                  options={"kp": 0.4, "ki": 1500, "kd": 0}, workspace=ws)
    assert r.status == "completed" and r.tracking_samples == flow[4].tracking_samples
    rows = wb.compare(["pid"], ["sine:10"], amplitude_um=2, offset_um=4, duration_s=0.05,
                      settle_s=0.01, seed=1, options={"pid": {"kp": 0.5, "ki": 2000, "kd": 0}},
                      out_dir="runs/cmp", workspace=ws)
    assert rows[0]["frequency_hz"] == 10 and rows[0]["controllers"]["pid"]["status"] == \
        "completed"


def test_the_api_raises_the_cli_s_one_line_errors(flow, capsys):
    ws = flow[0]
    with pytest.raises(OutputExistsError) as api:
        wb.acquire("runs/a.mcap", duration_s=0.1, seed=1, workspace=ws)
    code = main(["acquire", "--duration", "0.1", "--seed", "1", "--out", "runs/a.mcap",
                 "--workspace", str(ws)])
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert code == api.value.exit_code == 2
    assert str(api.value) in err and "\n" not in str(api.value)
    with pytest.raises(ConfigError, match="unknown excitation 'multsine'"):
        wb.acquire("runs/b.mcap", excitation="multsine", workspace=ws)
    with pytest.raises(ConfigError, match="does not take frequency_hz"):
        wb.acquire("runs/b.mcap", excitation="multisine", frequency_hz=3, workspace=ws)
    with pytest.raises(WorkbenchError, match="seed"):
        wb.trial("runs/x.mcap", controller="pid", seed=-1, workspace=ws)
    assert not (ws / "runs" / "b.mcap").exists()


def test_import_workbench_is_light_and_a_narmax_loads_without_torch(flow):
    """``import workbench`` pulls in no torch, rerun, polars or numba; resolving the API names
    stays light; a NARMAX load_model never imports torch."""
    ws = flow[0]
    code = f"""
import sys
import workbench as wb
heavy = ("torch", "rerun", "polars", "numba", "sklearn")
print("IMPORT", [m for m in heavy if m in sys.modules])
wb.acquire, wb.trial, wb.load_model, wb.read_log
print("NAMES", [m for m in heavy if m in sys.modules])
m = wb.load_model("models/n", workspace={str(ws)!r})
print("LOAD", m.family, "torch" in sys.modules)
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    lines = dict(line.split(" ", 1) for line in out.stdout.splitlines())
    assert lines["IMPORT"] == "[]"
    assert lines["NAMES"] == "[]"
    assert lines["LOAD"] == "narmax False"


def test_the_lazy_names_resolve_and_unknown_ones_do_not():
    assert set(wb.__all__) >= {"acquire", "read_log", "create_dataset", "train", "load_model",
                               "trial", "replay", "compare", "NarmaxRegressor", "ArxRegressor"}
    assert "NarmaxRegressor" in dir(wb)
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        wb.nope  # noqa: B018


def test_a_trial_through_the_api_is_the_clis_trial(flow):
    """Same arguments, same seed: the same request, so the same reference record and the same
    tracking, sample for sample."""
    ws, tr = flow[0], flow[4]
    assert main(["trial", "--plant", "p753", "--controller", "pid", "--model", "models/n",
                 "--reference", "sine", "--frequency", "10", "--amplitude", "2", "--offset",
                 "4", "--duration", "0.1", "--settle", "0.02", "--seed", "3", "--set",
                 "kp=0.5", "--set", "ki=2000", "--set", "kd=0", "--out", "runs/cli.mcap",
                 "--workspace", str(ws)]) == 0
    api_log, cli_log = (wb.read_log(p, workspace=ws) for p in ("runs/t.mcap", "runs/cli.mcap"))
    assert api_log.session["reference"] == cli_log.session["reference"]
    for column in ("reference", "displacement", "command"):
        np.testing.assert_array_equal(api_log.frame()[column].to_numpy(),
                                      cli_log.frame()[column].to_numpy())


def test_the_api_names_stay_functions_whatever_submodules_were_imported():
    """A submodule named like an API function would replace it on the package once imported
    (`workbench.replay` the module shadowed `workbench.replay` the function in CI)."""
    import importlib
    import pkgutil

    import workbench as wb

    for m in pkgutil.iter_modules(wb.__path__):
        if not m.ispkg and m.name != "__main__":
            importlib.import_module(f"workbench.{m.name}")
    for name in ("acquire", "read_log", "create_dataset", "train", "load_model", "trial",
                 "replay", "compare"):
        assert callable(getattr(wb, name)) and not isinstance(getattr(wb, name), type(wb)), name


def test_a_log_gives_its_phases_by_name(flow):
    ws, acq, ds, trained, tr = flow
    trial = wb.read_log("runs/t.mcap", workspace=ws)
    assert set(trial.phases) == {"rest", "settle", "tracking"}
    tracking = trial.phase("tracking")
    assert tracking.height == tr.tracking_samples == 1000  # 0.1 s at 10 kHz
    assert trial.phase("settle").height == 200 and trial.phase("rest").height == 1
    # the tracking phase is what `workbench metrics` scores: its RMS error is the trial's
    e = tracking["reference"].to_numpy() - tracking["displacement"].to_numpy()
    assert tr.metrics["rmse"] == pytest.approx(float(np.sqrt(np.mean(e ** 2))), rel=0.05)
    excitation = wb.read_log("runs/a.mcap", workspace=ws).phase("excitation")
    assert excitation.height == acq.excitation_samples == 5000
    with pytest.raises(wb.errors.LogFormatError, match="no phase 'tracking'.*excitation"):
        wb.read_log("runs/a.mcap", workspace=ws).phase("tracking")


def test_evaluate_through_the_api_is_the_clis_evaluate(flow, capsys):
    ws, acq, ds, trained, tr = flow
    api = wb.evaluate("models/n", logs=["runs/a.mcap"], workspace=ws)
    assert main(["evaluate", "models/n", "--log", "runs/a.mcap", "--json",
                 "--workspace", str(ws)]) == 0
    cli = json.loads(capsys.readouterr().out)
    assert api["free_run"] == cli["free_run"] and api["one_step"] == cli["one_step"]
    assert api["family"] == cli["family"] == "narmax" and api["trained_on"] == "io@v1"
    # a 3-neuron, 3-iteration model: far from perfect, far from nothing (measured 2026-12-16:
    # free run 2.8 % of range, one step 0.11 %); the record's own mean as a model scores 17.7 %
    assert 0 < api["free_run"]["nrmse"] < 0.08 and api["one_step"]["nrmse"] < 0.01
    version = wb.open_dataset("io", workspace=ws)
    assert version.id == "io@v1" and set(version.columns) >= {"command", "displacement"}
    on_test = wb.evaluate("models/n", dataset="io", split="test", workspace=ws)
    assert on_test["records"][0]["record"].startswith("io@v1:test")
    with pytest.raises(ConfigError, match="logs or on a dataset"):
        wb.evaluate("models/n", workspace=ws)
    with pytest.raises(ConfigError, match="split is train, val or test"):
        wb.evaluate("models/n", dataset="io", split="validation", workspace=ws)
