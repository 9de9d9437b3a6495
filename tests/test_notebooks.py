"""The tutorial notebooks (docs/notebooks/, issue 21) executed end to end with nbclient, in a
temporary workspace, and judged by the figures they compute — not merely "it ran".

Both run in one workspace, in order: compare-controllers.ipynb uses the model that
identify-a-stage.ipynb leaves in it (run alone, it identifies its own). Each notebook's last
code cell, tagged ``summary``, prints its figures as JSON; the bounds below sit well away from
the values measured when they were written (in the comments), so that a seed-level wobble does
not fail them but a broken stage, a model that no longer fits or a controller that no longer
tracks does. Warm numba cache, 2 shared cores: about 22 s of CPU for the first, 10 s for the
second (a cold cache adds the kernels' compilation, ≈ 35 s, once).
"""

import json
import os
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat", reason="the dev extra's nbformat runs the notebooks")
nbclient = pytest.importorskip("nbclient", reason="the dev extra's nbclient runs the notebooks")

ROOT = Path(__file__).resolve().parent.parent
NOTEBOOKS = ROOT / "docs" / "notebooks"
NAMES = ("identify-a-stage.ipynb", "compare-controllers.ipynb")
CELL_TIMEOUT_S = 300  # a cold numba cache compiles the NMPC in one cell: ≈ 50 s wall at load 8


def _execute(name: str, workspace: Path):
    """Run ``docs/notebooks/NAME`` in a fresh kernel whose workspace and current directory are
    ``workspace``; return the executed notebook."""
    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    client = nbclient.NotebookClient(nb, timeout=CELL_TIMEOUT_S, startup_timeout=120,
                                     kernel_name="python3",
                                     resources={"metadata": {"path": str(workspace)}})
    env = {**os.environ, "WORKBENCH_TUTORIAL_WORKSPACE": str(workspace),
           "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))}
    client.execute(env=env)
    return nb


def _summary(nb) -> dict:
    """The JSON the cell tagged ``summary`` printed."""
    cells = [c for c in nb.cells if "summary" in c.metadata.get("tags", [])]
    assert len(cells) == 1, "each notebook has one cell tagged 'summary'"
    text = "".join(o.get("text", "") for o in cells[0].outputs if o.output_type == "stream")
    return json.loads(text)


def _figures(nb) -> int:
    return sum("image/png" in o.get("data", {}) for c in nb.cells if c.cell_type == "code"
               for o in c.outputs)


@pytest.fixture(scope="module")
def executed(tmp_path_factory):
    """Both notebooks run in order in one temporary workspace; the repository's notebook folder
    is listed before and after (nothing may be written beside the notebooks)."""
    workspace = tmp_path_factory.mktemp("tutorial")
    before = sorted(p.name for p in NOTEBOOKS.iterdir())
    runs = {name: _execute(name, workspace) for name in NAMES}
    return workspace, runs, before


def test_the_committed_notebooks_carry_no_outputs():
    """Stripped, so their diffs stay readable: no outputs, no execution counts."""
    for name in NAMES:
        nb = nbformat.read(NOTEBOOKS / name, as_version=4)
        nbformat.validate(nb)
        code = [c for c in nb.cells if c.cell_type == "code"]
        assert code and all(not c.outputs and c.execution_count is None for c in code), name
        assert "parameters" in code[0].metadata.get("tags", []), f"{name}: first cell parameters"


def test_the_notebooks_write_only_into_their_workspace(executed):
    workspace, _, before = executed
    assert sorted(p.name for p in NOTEBOOKS.iterdir()) == before
    for made in ("runs/multisine.mcap", "runs/sine5.mcap", "models/narmax", "runs/pid.mcap",
                 "runs/nmpc.mcap", "runs/replay-nmpc.mcap", "runs/replay-twin.mcap"):
        assert (workspace / made).exists(), made
    assert any((workspace / "datasets").rglob("*.parquet"))


def test_identify_a_stage_finds_a_model_that_runs_free(executed):
    nb = executed[1]["identify-a-stage.ipynb"]
    s = _summary(nb)
    assert _figures(nb) == 3  # the record, the free run on the test split, the loop
    assert s["dataset"] == "p753-tutorial@v1"
    # free run on the test split: NRMSE 0.293 %, fit 97.9 % (README, full-size model: 0.10 %)
    assert s["free_run_test_nrmse_percent"] < 0.6
    assert s["free_run_test_fit_percent"] > 95
    assert s["one_step_test_nrmse_percent"] < s["free_run_test_nrmse_percent"] / 5  # 0.019 %
    # a 5 Hz, 10…100 V sine the model never saw: NRMSE 1.19 %; loop width measured 10.3 %
    # (p753 is calibrated to 12 % on a full-range 1 Hz sine), model 8.5 %
    assert s["free_run_sine_nrmse_percent"] < 2.5
    assert 8 < s["loop_width_measured_percent"] < 14
    assert abs(s["loop_width_model_percent"] - s["loop_width_measured_percent"]) < 4
    # the sklearn path: 94.3 % on the next second; TimeSeriesSplit folds 94.7 / 97.5 / 97.1 %
    # against the ARX's 92.4 / 90.5 / 92.2 %
    assert s["estimator_fit_next_second_percent"] > 90
    assert len(s["cv_narmax_fit_percent"]) == len(s["cv_arx_fit_percent"]) == 3
    assert min(s["cv_narmax_fit_percent"]) > 90
    assert sum(s["cv_narmax_fit_percent"]) > sum(s["cv_arx_fit_percent"]) + 6  # 96.4 vs 91.7
    # train narmax (LM), load_model, evaluate and the estimators: no torch (the train extra)
    assert s["torch_imported"] is False


def test_compare_controllers_nmpc_beats_the_pid(executed):
    nb = executed[1]["compare-controllers.ipynb"]
    s = _summary(nb)
    assert _figures(nb) == 1
    assert s["statuses"] == ["completed"] * 4
    # 50 Hz, 4 um sine, 0.3 s: PID 208.8 nm, NMPC 1.56 nm measured (1.52 nm true): 134x / 137x
    # (README, full-size model: 212 vs 1.35 nm, 157x)
    assert s["ratio_measured"] > 30 and s["ratio_true"] > 30
    assert s["nmpc_true_rmse_nm"] < 5
    assert s["pid_phase_margin_deg"] >= 40  # the robust tuner's own bound (69° measured)
    # a replay on the logged plant is the NMPC trial again, sample for sample; on the twin
    # (the model the NMPC predicts with) it is optimistic: 0.20 nm against the stage's 1.56 nm
    assert s["replay_reproduces_trial"] is True
    assert s["replay_rmse_nm"] == pytest.approx(s["nmpc_rmse_nm"], rel=1e-12)
    assert s["twin_rmse_nm"] < s["nmpc_rmse_nm"]
