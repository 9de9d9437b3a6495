"""`workbench run`: the stage cache (reuse, re-run on a changed input or a tampered output),
failures, and recipe checking; every committed recipe end to end in a tiny form is in the
`test_recipe_*.py` files (one a recipe, to spread them over the workers), held here to exist."""

import textwrap
from pathlib import Path

import pytest

from workbench.cli import main

from tiny_recipes import RECIPES, TINY, last_run


def test_every_committed_recipe_has_its_tiny_run():
    """Each recipe in pipelines/ has a tiny form and a `test_recipe_<name>.py` that runs it
    twice (`tiny_recipes.py`); a new recipe without them fails here."""
    assert RECIPES, "no recipes found in pipelines/"
    for recipe in RECIPES:
        assert recipe.stem in TINY, f"give {recipe.name} a tiny form in tests/tiny_recipes.py"
        test = Path(__file__).parent / f"test_recipe_{recipe.stem}.py"
        assert test.exists(), f"add {test.name} (see test_recipe_quickstart.py)"
        assert f'("{recipe.stem}", tmp_path)' in test.read_text(), \
            f"{test.name} runs another recipe"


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
