"""Packaging: a free distribution name, Python 3.11–3.13, the recipes shipped as package data
(``workbench run quickstart`` anywhere), a wheel that holds them, and a command line whose
every option says what it is and its default."""

import argparse
import json
import shutil
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

from workbench.cli import build_parser, main
from workbench.errors import ConfigError
from workbench.pipeline.lookup import locate, packaged

ROOT = Path(__file__).resolve().parent.parent
PROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]


def test_the_distribution_name_and_python_range():
    assert PROJECT["name"] == "piezo-workbench"  # "workbench" is another project on PyPI
    assert PROJECT["scripts"] == {"workbench": "workbench.cli:main"}
    spec = PROJECT["requires-python"]
    from packaging.specifiers import SpecifierSet

    allowed = SpecifierSet(spec)
    assert all(v in allowed for v in ("3.11.0", "3.12.1", "3.13.0")) and "3.14.0" not in allowed
    dev = " ".join(PROJECT["optional-dependencies"]["dev"])
    assert "PIPython" in dev and "filterpy" in dev


def test_every_recipe_of_pipelines_is_packaged_as_it_is():
    shipped = packaged()
    folder = sorted((ROOT / "pipelines").glob("*.toml"))
    assert folder and sorted(shipped) == [p.stem for p in folder]
    for p in folder:
        assert shipped[p.stem].read_bytes() == p.read_bytes()


def test_a_bare_name_is_the_packaged_recipe_and_a_file_wins(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert locate("quickstart") == packaged()["quickstart"]
    assert locate("quickstart.toml") == packaged()["quickstart"]
    mine = tmp_path / "quickstart.toml"
    mine.write_text("# a user's own recipe of the same name\n")
    assert locate("quickstart.toml") == Path("quickstart.toml")  # the file here, not ours
    with pytest.raises(ConfigError, match="no recipe 'quikstart'.*packaged: .*quickstart"):
        locate("quikstart")
    with pytest.raises(ConfigError, match="cannot read recipe sub/none.toml"):
        locate("sub/none.toml")


def test_run_quickstart_outside_the_checkout(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["run", "quickstart", "--dry-run", "--json", "--workspace", str(tmp_path)]) == 0
    stages = json.loads(capsys.readouterr().out)
    assert stages[0]["stage"] == "acquire" and stages[0]["command"][:2] == ["workbench",
                                                                           "acquire"]
    assert not list(tmp_path.iterdir())  # a dry run writes nothing


def test_the_wheel_holds_the_recipes_and_the_metadata(tmp_path):
    """Build the wheel as pip would (no isolation: the venv's setuptools) from a copy of the
    tree (a build writes egg-info and build/ beside the sources) and read it."""
    src = tmp_path / "src"
    shutil.copytree(ROOT, src, symlinks=True, ignore=shutil.ignore_patterns(
        ".git", ".venv", "build", "*.egg-info", "__pycache__", "runs", "demo", "models",
        ".pytest_cache"))
    out = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps",
                          "--no-build-isolation", "-q", "-w", str(tmp_path), str(src)],
                         capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-2000:]
    wheel = next(tmp_path.glob("piezo_workbench-*.whl"))
    with zipfile.ZipFile(wheel) as z:
        names = set(z.namelist())
        meta = z.read(next(n for n in names if n.endswith(".dist-info/METADATA"))).decode()
    assert {f"workbench/recipes/{p.name}" for p in (ROOT / "pipelines").glob("*.toml")} <= names
    assert "workbench/api.py" in names and "workbench/estimators.py" in names
    assert "Name: piezo-workbench" in meta and "Requires-Python: <3.14,>=3.11" in meta


def _options(parser, path=()):
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                sub.format_help()  # every help string formats, %(default)s included
                yield from _options(sub, (*path, name))
        elif not isinstance(action, argparse._HelpAction):
            yield " ".join(path), action


def test_every_option_says_what_it_is_and_its_default():
    missing, no_default, backticks = [], [], []
    for verb, a in _options(build_parser()):
        flag = f"{verb} {a.option_strings[-1] if a.option_strings else a.dest}"
        text = a.help or ""
        if not text:
            missing.append(flag)
        if a.default not in (None, False, [], argparse.SUPPRESS) and "default" not in text:
            no_default.append(flag)
        if "`" in text:
            backticks.append(flag)
    assert missing == [] and no_default == [] and backticks == []


def test_torch_is_the_train_extra_and_a_narmax_trains_without_it(tmp_path, monkeypatch, capsys):
    """torch is needed only by the families that train with it: without it installed
    (``sys.modules['torch'] = None`` makes ``import torch`` fail as on such a machine) a
    NARMAX still trains, and `train gru` is refused with the extra to install."""
    deps = " ".join(PROJECT["dependencies"])
    assert "torch" not in deps and PROJECT["optional-dependencies"]["train"] == ["torch==2.13.0"]
    ws = str(tmp_path)
    assert main(["acquire", "--plant", "p753", "--excitation", "multisine", "--duration", "0.5",
                 "--seed", "1", "--out", "runs/a.mcap", "--workspace", ws]) == 0
    assert main(["datasets", "create", "d", "--from", "runs/a.mcap", "--workspace", ws]) == 0
    monkeypatch.setitem(sys.modules, "torch", None)
    assert main(["train", "narmax", "--dataset", "d", "--out", "models/n", "--max-iter", "1",
                 "--hidden", "2", "--workspace", ws]) == 0
    capsys.readouterr()
    assert main(["train", "gru", "--dataset", "d", "--out", "models/g", "--workspace", ws]) == 1
    err = capsys.readouterr().err
    assert "piezo-workbench[train]" in err and "narmax" in err and "Traceback" not in err
