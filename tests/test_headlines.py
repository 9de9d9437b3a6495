"""The README's headline figures that reproduce in seconds, each asserted within a stated band.

Every run here is seeded and deterministic (bit-identical on one machine); the bands leave
room for another machine's floating point and small honest changes, but not for a regression
that halves or doubles a figure. Each assertion names the README row it holds and the value
measured when it was written. The figures that take minutes (the tracking table, the recipes'
PID/NMPC ratios, GRU + IFTSMC, the delay-robust NMPC, the NARMAX and GRU NRMSEs) are held by
the recipes instead: their stages carry `expect` bands, and report.md flags a figure outside
its band (docs/pipelines.md).
"""

import contextlib
import io
import json

import pytest

from workbench.cli import main


def wb(ws, *args) -> dict:
    """``workbench ARGS --json --workspace WS`` in this process; its JSON output."""
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main([*map(str, args), "--json", "--workspace", str(ws)])
    assert code == 0, f"workbench {' '.join(map(str, args))} exited {code}"
    return json.loads(out.getvalue())


def within(value, expected, rel):
    """|value − expected| ≤ rel·expected: the band a headline figure is held in."""
    return abs(value - expected) <= rel * abs(expected)


@pytest.fixture(scope="module")
def ws(tmp_path_factory):
    return tmp_path_factory.mktemp("headlines")


@pytest.fixture(scope="module")
def identification(ws):
    """The `identification` check's records: a 20 s 1–200 Hz multisine (seed 11) to identify
    from and a fresh 2 s one (seed 12) to judge on, p753 at 10 kHz."""
    common = ["--plant", "p753", "--excitation", "multisine", "--band", "1:200", "--rate", "10000"]
    wb(ws, "acquire", *common, "--duration", "20", "--seed", "11", "--out", "runs/train.mcap")
    wb(ws, "acquire", *common, "--duration", "2", "--seed", "12", "--out", "runs/test.mcap")
    return wb(ws, "datasets", "create", "id", "--from", "runs/train.mcap")


def test_readme_identification_arx_nrmse(ws, identification):
    """README, Results on the simulator: "ARX's 2.6 %" free-run NRMSE on p753.
    Measured when written: 2.5995 %; band ±10 %."""
    wb(ws, "train", "arx", "--dataset", "id", "--out", "models/arx")
    free = wb(ws, "evaluate", "models/arx", "--log", "runs/test.mcap")["free_run"]
    assert free["samples"] == 20000
    assert within(free["nrmse"], 0.026, 0.10), free


# na = 3 reproduces too (0.006675 um, measured by hand) but its training costs 31 s of CPU:
# the README's figure stays held by `tools/tie_tables.py`, not here
@pytest.mark.parametrize("na, expected_um", [(0, 0.548)])
def test_readme_table_i_hysteresis_submodel(ws, na, expected_um):
    """README: "Table I of `001_…` (hysteresis submodel on a 1 Hz sine, one-step RMS):
    na = 0 0.548 µm (paper 0.567), na = 3 0.0067 µm (paper 0.0012)" — `tools/tie_tables.py`'s
    settings: paper form, nb = 2, 5 neurons, no creep, LM on one-step error. Measured when
    written: 0.54751 um; band ±25 % (the paper's 0.567 is inside, a doubled error is not)."""
    sine = ["--plant", "p753", "--rate", "10000", "--excitation", "sine", "--frequency", "1",
            "--amplitude", "40", "--offset", "50"]
    if not (ws / "runs" / "hys.mcap").exists():
        wb(ws, "acquire", *sine, "--duration", "6", "--seed", "1", "--out", "runs/hys.mcap")
        wb(ws, "acquire", *sine, "--duration", "3", "--seed", "2", "--out", "runs/hys_test.mcap")
        wb(ws, "datasets", "create", "hys", "--from", "runs/hys.mcap")
    wb(ws, "train", "narmax", "--dataset", "hys", "--out", f"models/hys{na}", "--form", "paper",
       "--na", na, "--nb", 2, "--hidden", 5, "--creep", "none", "--loss", "one-step")
    one_step = wb(ws, "evaluate", f"models/hys{na}", "--log", "runs/hys_test.mcap")["one_step"]
    assert within(one_step["rmse"], expected_um, 0.25), one_step


@pytest.mark.parametrize("target, seed, measured_nm", [(30, 1, -2.6), (40, 2, 0.6)])
def test_readme_stick_slip_positioning(ws, target, seed, measured_nm):
    """README: "stick–slip positioning on `passd` ends 0.2 nm from a 30 µm target and 0.4 nm
    from 40 µm (`004_…`: < 50 nm)" — the `control-seeds` check's 20 s trial, unseeded there;
    seeded here as in the `stick_slip` recipe. Measured when written: −2.6 nm (30 µm, seed 1),
    +0.6 nm (40 µm, seed 2), +1.8 nm at 30 µm unseeded: it moves by a few nm with the noise
    seed, so the README's 0.2 / 0.4 nm are single draws. Held at 10 nm: 4× the worst seen,
    5× inside the paper's bar (which test_passd.py holds on 6 s trials)."""
    result = wb(ws, "trial", "--plant", "passd", "--controller", "passd", "--reference", "step",
                "--target", target, "--duration", 20, "--seed", seed,
                "--out", f"runs/passd{target}.mcap")
    assert result["status"] == "completed"
    assert abs(result["final_error"]) < 10e-3, (result["final_error"], measured_nm)
    assert result["samples"] == 20_000  # 20 s at the preset's 1 kHz
