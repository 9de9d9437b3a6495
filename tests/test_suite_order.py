"""The suite's schedule (conftest.COSTLIEST_FIRST) names test files that exist: a renamed or
split file would silently drop to the back of the queue."""

from pathlib import Path

from conftest import COSTLIEST_FIRST


def test_the_costliest_first_list_names_existing_test_files():
    here = Path(__file__).parent
    missing = [name for name in COSTLIEST_FIRST if not (here / name).is_file()]
    assert not missing, f"conftest.COSTLIEST_FIRST names no such file: {missing}"
    assert len(set(COSTLIEST_FIRST)) == len(COSTLIEST_FIRST)
