"""`workbench run`: every committed recipe end to end in a tiny form, the stage cache (reuse,
re-run on a changed input or a tampered output), failures, and recipe checking."""

import json
import textwrap
from pathlib import Path

import pytest

from workbench.cli import main

from conftest import ROOT, run_cli

# The tiny form of every committed recipe: --set overrides that keep it to seconds.
TINY = {
    "quickstart": ["duration=2", "trial=0.1", "train.max-iter=10", "compare.references=sine:50"],
    "rig_emulated": ["duration=10", "trial=1", "check.trips=20"],
    "cheng2016_nmpc": ["duration=2", "control=2", "trial=0.1", "test=0.2", "na0.max-iter=5",
                       "na3.max-iter=5", "control-model.max-iter=5",
                       "model.max-iter=5", "table4.references=sine:50",
                       "table5-0g.references=sine:50", "table5-260g.references=sine:50",
                       "table5-760g.references=sine:50"],
    "delay_ekf": ["duration=20", "iterations=200", "trial=0.5", "table1.references=sine:1",
                  "narmax.max-iter=5", "step.duration=1", "step-no-ekf.duration=1"],
    "gru_iftsmc": ["duration=2", "iterations=30", "trial=0.3", "train.hidden=4",
                   "train.window=128", "train.burn-in=32", "table4.references=sine:1",
                   "table5.references=sine:10"],
    "stick_slip": ["duration=2", "iterations=3", "positioning=3", "train.windows=100"],
}
# What a second run re-runs anyway: stages on a (here emulated) device, and everything fed by
# what they measured afresh.
RERUN = {"rig_emulated": {"emulator": "serving", "check": "ran", "acquire": "ran", "dataset": "ran",
                          "train": "ran", "pid": "ran", "nmpc": "ran", "metrics": "ran",
                          "view": "ran"}}
RECIPES = sorted((ROOT / "pipelines").glob("*.toml"))


def last_run(ws: Path, name: str) -> dict:
    runs = sorted((ws / "runs" / name).glob("2*/run.json"))
    return json.loads(runs[-1].read_text())


@pytest.mark.parametrize("recipe", RECIPES, ids=[r.stem for r in RECIPES])
def test_every_recipe_runs_tiny_and_a_second_run_reuses_every_stage(recipe, tmp_path):
    assert recipe.stem in TINY, f"give {recipe.name} a tiny form in TINY"
    sets = [a for s in TINY[recipe.stem] for a in ("--set", s)]
    run_cli("run", recipe, *sets, "--workspace", tmp_path, timeout=600)
    first = last_run(tmp_path, recipe.stem)
    assert first["status"] == "succeeded"
    assert {s["status"] for s in first["stages"]} <= {"ran", "serving"}
    for stage in first["stages"]:
        for out, digest in stage["outputs"].items():
            assert digest, f"{stage['name']} recorded no hash for {out}"

    again = run_cli("run", recipe, *sets, "--workspace", tmp_path, timeout=600)
    second = last_run(tmp_path, recipe.stem)
    assert second["id"] != first["id"]
    expected = RERUN.get(recipe.stem) or {s["name"]: "cached" for s in first["stages"]}
    assert {s["name"]: s["status"] for s in second["stages"]} == expected
    if recipe.stem not in RERUN:
        assert "reused from the cache" in again.stdout
    report = (tmp_path / "runs" / recipe.stem / second["id"] / "report.md").read_text()
    for stage in first["stages"]:
        assert f"## {stage['name']}" in report
    if recipe.stem == "quickstart":
        assert "(../../demo.rrd)" in report and "| sine 50 Hz |" in report
    if recipe.stem == "rig_emulated":
        assert "stopped background stage emulator" in again.stdout
        assert not (tmp_path / "runs" / "pea0").exists()  # the emulator took its link away
        assert "rig_nmpc.mcap" in report


def write(path: Path, text: str) -> Path:
    path.write_text(textwrap.dedent(text))
    return path


SMALL = """\
    [pipeline]
    name = "small"

    [vars]
    seed = 1

    [stage.acquire]
    verb = "acquire"
    excitation = "multisine"
    band = "1:100"
    duration = 0.2
    settle = 0
    seed = "${seed}"
    out = "runs/a.mcap"

    [stage.dataset]
    verb = "datasets create"
    args = ["small"]
    from = "runs/a.mcap"

    [stage.view]
    verb = "view"
    args = ["small"]
    save = "runs/small.rrd"
"""


def statuses(ws: Path) -> dict[str, str]:
    return {s["name"]: s["status"] for s in last_run(ws, "small")["stages"]}


def test_a_changed_input_reruns_what_depends_on_it_and_a_hand_edited_output_is_kept(tmp_path, capsys):
    recipe = write(tmp_path / "small.toml", SMALL)
    ws = tmp_path / "ws"
    assert main(["run", str(recipe), "--workspace", str(ws)]) == 0
    assert statuses(ws) == {"acquire": "ran", "dataset": "ran", "view": "ran"}
    assert main(["run", str(recipe), "--workspace", str(ws)]) == 0
    assert statuses(ws) == {"acquire": "cached", "dataset": "cached", "view": "cached"}

    assert main(["run", str(recipe), "--workspace", str(ws), "--set", "seed=2"]) == 0
    assert statuses(ws) == {"acquire": "ran", "dataset": "ran", "view": "ran"}
    assert "small@v2" in last_run(ws, "small")["stages"][1]["outputs"]["dataset:small"]

    # An output edited by hand is the user's now: refused, named, and remade only on --force.
    with open(ws / "runs" / "small.rrd", "ab") as f:
        f.write(b"edited by hand")
    edited = (ws / "runs" / "small.rrd").read_bytes()
    assert main(["run", str(recipe), "--workspace", str(ws), "--set", "seed=2"]) == 2
    assert "would replace 'runs/small.rrd'" in capsys.readouterr().err
    assert (ws / "runs" / "small.rrd").read_bytes() == edited
    assert main(["run", str(recipe), "--workspace", str(ws), "--set", "seed=2", "--only", "view",
                 "--force"]) == 0
    assert statuses(ws)["view"] == "ran"
    assert (ws / "runs" / "small.rrd").read_bytes() != edited

    assert main(["run", str(recipe), "--workspace", str(ws), "--set", "seed=2",
                 "--from", "dataset"]) == 0
    assert statuses(ws) == {"acquire": "not selected", "dataset": "ran", "view": "ran"}


def test_changed_workbench_code_reruns_every_stage(tmp_path, monkeypatch):
    from workbench.pipeline import runner

    recipe = write(tmp_path / "small.toml", SMALL)
    ws = tmp_path / "ws"
    assert main(["run", str(recipe), "--workspace", str(ws)]) == 0
    monkeypatch.setattr(runner, "code_fingerprint", lambda: "an edited checkout")
    assert main(["run", str(recipe), "--workspace", str(ws)]) == 0
    assert statuses(ws) == {"acquire": "ran", "dataset": "ran", "view": "ran"}
    assert main(["run", str(recipe), "--workspace", str(ws)]) == 0
    assert statuses(ws) == {"acquire": "cached", "dataset": "cached", "view": "cached"}


def test_a_failed_stage_stops_the_run_naming_it_and_what_finished_stays_cached(tmp_path, capsys):
    recipe = write(tmp_path / "small.toml", SMALL.replace('''[stage.view]
    verb = "view"
    args = ["small"]
    save = "runs/small.rrd"''', '''[stage.trial]
    verb = "trial"
    controller = "nmpc"
    amplitude = 2
    offset = 4
    duration = 0.1
    out = "runs/t.mcap"'''))
    ws = tmp_path / "ws"
    assert main(["run", str(recipe), "--workspace", str(ws)]) == 1  # a failed stage: runtime
    err = capsys.readouterr().err
    assert "stage 'trial'" in err and "--from trial" in err
    run = last_run(ws, "small")
    assert run["status"] == "failed"
    assert [s["status"] for s in run["stages"]] == ["ran", "ran", "failed"]
    log = ws / "runs" / "small" / run["id"] / "logs" / "trial.log"
    assert "--model" in log.read_text()  # the trial's own error, kept with the run
    assert main(["run", str(recipe), "--workspace", str(ws)]) == 1
    assert [s["status"] for s in last_run(ws, "small")["stages"]] == ["cached", "cached", "failed"]


@pytest.mark.parametrize("edit, message", [
    (('band = "1:100"', 'band = "1:100"\n    bandwidth = 3'), "small.toml:11: stage 'acquire': "
     "`workbench acquire` has no option --bandwidth"),
    (('settle = 0', 'settle_s = 0'), "has no option --settle_s"),
    (('verb = "view"', 'verb = "veiw"'), "small.toml:22: stage 'view' has unknown verb 'veiw'"),
    (('seed = 1', 'seed = 1\n    unused = 3'), "small.toml:6: variable 'unused' is read by no stage"),
    (('seed = "${seed}"', 'seed = "${sede}"'), "uses ${sede}, which [vars] does not define"),
    (('from = "runs/a.mcap"', 'from = "runs/b.mcap"'),
     "stage 'dataset' reads 'runs/b.mcap', which is not in"),
    (('args = ["small"]\n    save', 'args = ["other"]\n    save'), "stage 'view' reads 'other'"),
    (('[stage.acquire]', '[stage.acquire]\n    force = true'), "has no option --force"),
])
def test_a_bad_recipe_is_refused_before_anything_runs_pointing_at_its_line(tmp_path, capsys,
                                                                           edit, message):
    old, new = edit
    assert old in SMALL
    recipe = write(tmp_path / "small.toml", SMALL.replace(old, new, 1))
    ws = tmp_path / "ws"
    assert main(["run", str(recipe), "--workspace", str(ws)]) == 2
    err = capsys.readouterr().err
    assert message in err, err
    assert not (ws / "runs").exists()  # nothing ran


def test_an_override_nothing_reads_is_refused(tmp_path, capsys):
    recipe = write(tmp_path / "small.toml", SMALL)
    for item, message in [("sead=2", "has no variable 'sead'"),
                          ("acquire.durration=1", "has no option --durration"),
                          ("acquer.duration=1", "has no stage 'acquer'")]:
        assert main(["run", str(recipe), "--workspace", str(tmp_path), "--set", item]) == 2
        assert message in capsys.readouterr().err


def test_dry_run_prints_the_commands_and_runs_nothing(tmp_path, capsys):
    recipe = write(tmp_path / "small.toml", SMALL)
    assert main(["run", str(recipe), "--workspace", str(tmp_path), "--dry-run",
                 "--set", "acquire.duration=1"]) == 0
    out = capsys.readouterr().out
    assert "acquire: workbench acquire --excitation multisine --band 1:100 --duration 1 " in out
    assert not (tmp_path / "runs").exists()
