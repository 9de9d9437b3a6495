"""The suite's own machinery: the schedule (conftest.COSTLIEST_FIRST) names test files that
exist (a renamed or split file would silently drop to the back of the queue), and the
session-shared workspaces (conftest.shared_workspace) are built once and copied per caller."""

from pathlib import Path

import conftest
from conftest import COSTLIEST_FIRST, shared_workspace


def test_the_costliest_first_list_names_existing_test_files():
    here = Path(__file__).parent
    missing = [name for name in COSTLIEST_FIRST if not (here / name).is_file()]
    assert not missing, f"conftest.COSTLIEST_FIRST names no such file: {missing}"
    assert len(set(COSTLIEST_FIRST)) == len(COSTLIEST_FIRST)


def test_a_shared_workspace_is_built_once_and_each_caller_gets_its_own_copy(
        tmp_path_factory, monkeypatch):
    calls = []

    def run_main(*argv):  # records each command; "writes" its --out as a file
        calls.append(argv)
        ws = Path(argv[argv.index("--workspace") + 1])
        (ws / argv[argv.index("--out") + 1]).write_text(" ".join(argv[:-2]))

    monkeypatch.setattr(conftest, "run_main", run_main)
    steps = [("acquire", "--out", "a.txt"), ("train", "--out", "b.txt")]
    first = shared_workspace(tmp_path_factory, "shared", steps)
    second = shared_workspace(tmp_path_factory, "shared", steps)
    assert [c[0] for c in calls] == ["acquire", "train"]  # built once, in order
    assert first != second and (second / "b.txt").read_text() == "train --out b.txt"
    (first / "a.txt").write_text("changed")  # a caller's writes stay in its copy
    assert (second / "a.txt").read_text() == "acquire --out a.txt"
    assert not (first / ".complete").exists()
    shared_workspace(tmp_path_factory, "shared", [("acquire", "--out", "c.txt")])
    assert len(calls) == 3  # other steps, another build
    monkeypatch.setattr(conftest, "source_hash", lambda: "another package")
    shared_workspace(tmp_path_factory, "shared", steps)
    assert len(calls) == 5  # changed code: built afresh
