"""A recipe stage's ``expect`` bands: report.md flags a figure outside its recorded band (and
one the stage did not print), keeps quiet about those within, and a bad band is refused at
its line before anything runs."""

import re
import textwrap

import pytest

from workbench.cli import main

RECIPE = """\
    [pipeline]
    name = "bands"

    [stage.acquire]
    verb = "acquire"
    excitation = "multisine"
    band = "1:100"
    duration = 0.2
    settle = 0
    seed = 1
    out = "runs/a.mcap"
    json = true
    expect = { samples = [2001, 2001], "displacement_range_um.1" = [13.0, 13.8], clipped = [0, 0], "displacement_range_um.1 / displacement_range_um.0" = [14.5, 15.3] }
"""


EXPECT = RECIPE.splitlines()[-1].strip()


@pytest.fixture(scope="module")
def shared(tmp_path_factory):
    """One workspace for the runs below: the first acquires, the others reuse its stage
    (``expect`` is not part of a stage's cache key: a band changed reads the same output)."""
    return tmp_path_factory.mktemp("bands")


def _run(tmp_path, text, capsys):
    recipe = tmp_path / "bands.toml"
    recipe.write_text(textwrap.dedent(text))
    ws = tmp_path / "ws"
    code = main(["run", str(recipe), "--workspace", str(ws)])
    captured = capsys.readouterr()
    reports = sorted((ws / "runs" / "bands").glob("2*/report.md"))
    return code, captured, reports[-1].read_text() if reports else ""


def _row(report, key):
    return next(line for line in report.splitlines() if line.startswith(f"| `{key}` |"))


def test_figures_within_their_bands_are_reported_as_such(shared, capsys):
    code, _, report = _run(shared, RECIPE, capsys)
    assert code == 0
    # written when 2001 samples and a 13.3957 um peak were measured (seed 1, p753)
    assert re.fullmatch(r"\| `samples` \| 2001 \| 2001 … 2001 \| within \|", _row(report, "samples"))
    assert "| 13.4 | 13 … 13.8 | within |" in _row(report, "displacement_range_um.1")
    # a ratio of two figures, as a recipe states PID/NMPC: 13.3957 / 0.89884 = 14.90
    assert "| 14.9 | 14.5 … 15.3 | within |" in _row(report,
                                                   "displacement_range_um.1 / displacement_range_um.0")
    assert "outside the band" not in report


def test_a_figure_outside_its_band_and_a_missing_one_are_flagged(shared, capsys):
    text = RECIPE.replace('"displacement_range_um.1" = [13.0, 13.8]',
                          '"displacement_range_um.1" = [13.5, 14.0], nosuch = [0, 1]')
    code, _, report = _run(shared, text, capsys)
    assert code == 0  # a flag for the reader, not a failed run
    assert _row(report, "displacement_range_um.1").endswith("| **OUTSIDE** |")
    assert _row(report, "nosuch").endswith("| — | 0 … 1 | **missing** |")
    assert _row(report, "samples").endswith("| within |")
    assert ("**2 figure(s) outside the band recorded in the recipe**: acquire: "
            "`displacement_range_um.1`, acquire: `nosuch`") in report


def test_a_cached_stage_is_checked_against_its_bands_too(shared, capsys):
    _run(shared, RECIPE, capsys)
    tighter = RECIPE.replace("samples = [2001, 2001]", "samples = [1, 2]")
    code, captured, report = _run(shared, tighter, capsys)
    assert code == 0 and "reused from the cache" in captured.out
    assert _row(report, "samples").endswith("| **OUTSIDE** |")


def test_bad_bands_are_refused_at_their_line(tmp_path, capsys):
    for old, new, message in [
            ("samples = [2001, 2001]", "samples = [2002, 2001]",
             "bands.toml:13: stage 'acquire': expect.samples must be [low, high] with low <= high"),
            ("samples = [2001, 2001]", 'samples = "2001"', "expect.samples must be [low, high]"),
            ("json = true\n", "", "bands.toml:12: stage 'acquire': expect reads the figures from "
             "the command's --json output; add json = true"),
            (EXPECT, "expect = 3", "expect is a table of KEY = [low, high]")]:
        assert old in RECIPE
        code, captured, _ = _run(tmp_path, RECIPE.replace(old, new, 1), capsys)
        assert code == 2 and message in captured.err, captured.err
        assert not (tmp_path / "ws" / "runs").exists()
