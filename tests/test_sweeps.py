"""Recipe matrices: a stage expanded over the product of listed values, each cell its own cached
stage; refused when its cells would collide or a variable goes nowhere; run side by side in a
pool of workers with results identical to the serial run; a failed cell fails only itself."""

import json
import textwrap
from pathlib import Path

import pytest

from workbench.cli import build_parser, main
from workbench.cli.verbs import verbs
from workbench.logs import read_log
from workbench.pipeline.recipe import RecipeError, load

SWEEP = """\
    [pipeline]
    name = "sweep"

    [vars]
    duration = 0.05

    [stage.trial]
    verb = "trial"
    plant = "p753"
    plant-arg = ["mechanics.payload_g=${g}"]
    controller = "pid"
    set = ["kp=0.5", "ki=3000", "kd=0"]
    reference = "sine"
    frequency = "${f}"
    amplitude = 4
    offset = 4
    duration = "${duration}"
    seed = 7
    out = "runs/trial_${f}_${g}.mcap"

    [stage.trial.matrix]
    f = [10, 50]
    g = [0, 760]
"""


@pytest.fixture(scope="module")
def table():
    return verbs(build_parser())


def write(path: Path, text: str) -> Path:
    path.write_text(textwrap.dedent(text))
    return path


def test_a_matrix_expands_into_one_stage_per_cell_with_its_values_substituted(tmp_path, table):
    recipe = load(write(tmp_path / "sweep.toml", SWEEP), table)
    names = [s.name for s in recipe.stages]
    assert names == ["trial[f=10,g=0]", "trial[f=10,g=760]", "trial[f=50,g=0]",
                     "trial[f=50,g=760]"]
    cell = recipe.stages[1]
    assert cell.group == "trial" and cell.cell == {"f": 10, "g": 760}
    argv = cell.argv()
    assert argv[argv.index("--plant-arg") + 1] == "mechanics.payload_g=760"  # inside a list
    assert argv[argv.index("--frequency") + 1] == "10"
    assert argv[argv.index("--out") + 1] == "runs/trial_10_760.mcap"
    assert cell.options["frequency"] == 10  # a whole "${f}" keeps the value's type
    assert recipe.stage("trial").name == "trial[f=10,g=0]"


def test_a_matrix_key_that_is_an_option_of_the_command_sets_it_per_cell(tmp_path, table):
    text = SWEEP.replace("seed = 7\n", "").replace("g = [0, 760]", "g = [0]\n    seed = [1, 2]")
    recipe = load(write(tmp_path / "sweep.toml", text.replace("_${g}.mcap", "_${g}_${seed}.mcap")),
                  table)
    assert [s.options["seed"] for s in recipe.stages] == [1, 2, 1, 2]
    assert recipe.stages[1].name == "trial[f=10,g=0,seed=2]"


@pytest.mark.parametrize("edit, message", [
    (('out = "runs/trial_${f}_${g}.mcap"', 'out = "runs/trial_${f}.mcap"'),
     "sweep.toml:19: stage 'trial': cells trial[f=10,g=0] and trial[f=10,g=760] both write "
     "'runs/trial_10.mcap'"),
    (("g = [0, 760]", "g = [0, 760]\n    h = [1, 2]"),
     "sweep.toml:24: stage 'trial': matrix variable 'h' is used by no option"),
    (("g = [0, 760]", "g = [0, 760]\n    bandwidth = [1, 2]"),
     "`workbench trial` has no option --bandwidth"),
    (("g = [0, 760]", "g = [0, 760]\n    duration = [1, 2]"),
     "matrix variable 'duration' is also a [vars] variable"),
    (("g = [0, 760]", "g = [0, 0]"), "takes a list of distinct numbers or strings"),
    (("g = [0, 760]", "g = []"), "takes a list of distinct numbers or strings"),
    (("seed = 7\n", "seed = 7\n    [stage.trial.matrix.x]\n"), "takes a list"),
])
def test_a_bad_matrix_is_refused_naming_the_line(tmp_path, table, edit, message):
    old, new = edit
    assert old in SWEEP
    path = write(tmp_path / "sweep.toml", SWEEP.replace(old, new, 1))
    with pytest.raises(RecipeError) as info:
        load(path, table)
    assert message in str(info.value), str(info.value)


def test_a_bad_matrix_refused_by_run_before_anything_runs(tmp_path, capsys):
    path = write(tmp_path / "sweep.toml", SWEEP.replace("g = [0, 760]", "g = [0, 760]\n    h = [1]"))
    assert main(["run", str(path), "--workspace", str(tmp_path / "ws"), "--jobs", "2"]) == 2
    assert "matrix variable 'h' is used by no option" in capsys.readouterr().err
    assert not (tmp_path / "ws" / "runs").exists()


def end_metrics(path: Path) -> dict:
    return read_log(path, topics=set()).end["metrics"]


def test_cells_in_a_pool_match_the_serial_run_bit_for_bit_and_a_failed_cell_fails_alone(
        tmp_path, capsys):
    # f = -1 is refused by `trial` (exit 2): those two cells fail, the other two complete, and
    # the stage that reads a good cell's log runs while the one reading a failed cell's is not run
    text = SWEEP.replace("f = [10, 50]", "f = [10, -1]") + textwrap.dedent("""\
        [stage.good]
        verb = "metrics"
        args = ["runs/trial_10_0.mcap"]

        [stage.bad]
        verb = "metrics"
        args = ["runs/trial_-1_0.mcap"]
    """)
    path = write(tmp_path / "sweep.toml", text)
    runs = {}
    for jobs in ("1", "2"):
        ws = tmp_path / f"ws{jobs}"
        assert main(["run", str(path), "--workspace", str(ws), "--jobs", jobs]) == 1
        err = capsys.readouterr().err
        assert "2 stages failed: 'trial[f=-1,g=0]', 'trial[f=-1,g=760]'" in err, err
        assert "1 stage(s) depending on them not run" in err
        run = json.loads(sorted((ws / "runs" / "sweep").glob("2*/run.json"))[-1].read_text())
        runs[jobs] = run
        assert {s["name"]: s["status"] for s in run["stages"]} == {
            "trial[f=10,g=0]": "ran", "trial[f=10,g=760]": "ran", "trial[f=-1,g=0]": "failed",
            "trial[f=-1,g=760]": "failed", "good": "ran", "bad": "not run"}
    for name in ("trial_10_0.mcap", "trial_10_760.mcap"):
        assert end_metrics(tmp_path / "ws1" / "runs" / name) == \
            end_metrics(tmp_path / "ws2" / "runs" / name)
    assert end_metrics(tmp_path / "ws1" / "runs" / "trial_10_0.mcap") != \
        end_metrics(tmp_path / "ws1" / "runs" / "trial_10_760.mcap")  # the payload mattered
    assert runs["2"]["executor"] == "2 local processes"

    report = sorted((tmp_path / "ws2" / "runs" / "sweep").glob("2*/report.md"))[-1].read_text()
    assert "## trial — matrix of 4 cells" in report
    assert "| f | g | status | RMS (um) |" in report
    rms = end_metrics(tmp_path / "ws2" / "runs" / "trial_10_760.mcap")["rmse"]
    assert f"| 10 | 760 | ran | {rms:.4g} |" in report
    assert "| -1 | 0 | failed | — |" in report

    # again in the pool: the finished cells are reused, the failed ones tried again
    assert main(["run", str(path), "--workspace", str(tmp_path / "ws2"), "--jobs", "2"]) == 1
    again = json.loads(sorted((tmp_path / "ws2" / "runs" / "sweep").glob("2*/run.json"))[-1]
                       .read_text())
    assert [s["status"] for s in again["stages"]] == ["cached", "cached", "failed", "failed",
                                                      "cached", "not run"]


def test_only_selects_every_cell_of_a_matrix_stage_or_one_cell(tmp_path, capsys):
    path = write(tmp_path / "sweep.toml", SWEEP)
    ws = str(tmp_path / "ws")
    assert main(["run", str(path), "--workspace", ws, "--dry-run", "--only", "trial"]) == 0
    assert capsys.readouterr().out.count("trial[") == 4
    assert main(["run", str(path), "--workspace", ws, "--dry-run", "--only",
                 "trial[f=50,g=0]"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("trial[f=50,g=0]: workbench trial") and out.count("trial[") == 1
