"""Every committed recipe end to end in a tiny form, run twice: the helper behind the
`test_recipe_*.py` files, one file per recipe so that `--dist loadfile` spreads the recipes
over the workers (in one file they ran one after another on one worker, 4 of the suite's
10 minutes). `test_pipeline.py` checks that every recipe in `pipelines/` has its file."""

import contextlib
import json
import os
from pathlib import Path

from conftest import ROOT
from conftest import run_main as run_cli  # in this process: the runner starts what needs its own

from workbench.executor import WORKER_ENV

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


def runs_tiny_and_a_second_run_reuses_every_stage(stem: str, tmp_path: Path) -> None:
    """Run ``pipelines/STEM.toml`` in its tiny form twice in ``tmp_path``: the first run
    succeeds with a hash for every output, the second reuses every stage (or re-runs exactly
    what `RERUN` names), and report.md has a section per stage."""
    recipe = ROOT / "pipelines" / f"{stem}.toml"
    sets = [a for s in TINY[stem] for a in ("--set", s)]
    with serial():
        _runs_twice(stem, recipe, sets, tmp_path)


@contextlib.contextmanager
def serial():
    """Every sweep one task at a time, in this process: the recipe's stages and a compare
    stage's cells, as in a worker of a sweep (`workbench.executor.WORKER_ENV`). The default,
    a pool of this machine's cores whose workers each import the package afresh (≈ 3.5 s of
    CPU apiece, a cheng2016_nmpc run 30 s of CPU against 21 s), is test_sweeps.py's subject
    and would add only those imports here."""
    saved = os.environ.get(WORKER_ENV)
    os.environ[WORKER_ENV] = "1"
    try:
        yield
    finally:
        if saved is None:
            del os.environ[WORKER_ENV]
        else:
            os.environ[WORKER_ENV] = saved


def _runs_twice(stem: str, recipe: Path, sets: list[str], tmp_path: Path) -> None:
    run_cli("run", recipe, *sets, "--workspace", tmp_path, timeout=600)
    first = last_run(tmp_path, stem)
    assert first["status"] == "succeeded"
    assert {s["status"] for s in first["stages"]} <= {"ran", "serving"}
    for stage in first["stages"]:
        for out, digest in stage["outputs"].items():
            assert digest, f"{stage['name']} recorded no hash for {out}"

    again = run_cli("run", recipe, *sets, "--workspace", tmp_path, timeout=600)
    second = last_run(tmp_path, stem)
    assert second["id"] != first["id"]
    expected = RERUN.get(stem) or {s["name"]: "cached" for s in first["stages"]}
    assert {s["name"]: s["status"] for s in second["stages"]} == expected
    if stem not in RERUN:
        assert "reused from the cache" in again.stdout
    report = (tmp_path / "runs" / stem / second["id"] / "report.md").read_text()
    for stage in first["stages"]:
        assert f"## {stage['name']}" in report
    if stem == "quickstart":
        assert "(../../demo.rrd)" in report and "| sine 50 Hz |" in report
    if stem == "rig_emulated":
        assert "stopped background stage emulator" in again.stdout
        assert not (tmp_path / "runs" / "pea0").exists()  # the emulator took its link away
        assert "rig_nmpc.mcap" in report
