"""`workbench import`: records from other systems become ordinary session logs."""

import numpy as np
import polars as pl
import pytest
from conftest import run_main as run_cli  # in this process: no command here needs its own
from scipy.io import savemat

from workbench.errors import ConfigError, LogFormatError
from workbench.importing import ImportConfig, import_record
from workbench.logs import read_log
from workbench.provenance import sha256_file


def _record(n=4000, fs=2000.0):
    t = np.arange(n) / fs
    u = 5 * np.sin(2 * np.pi * 3 * t)
    return t, u, 0.1 * u + 0.01


def _csv(path, sep=","):
    t, u, y = _record()
    pl.DataFrame({"t_s": t, "force_n": u, "pos_um": y}).write_csv(path, separator=sep)
    return t, u, y


def _import(src, out, **kw):
    columns = kw.pop("columns", {"command": "force_n", "displacement": "pos_um"})
    return import_record(ImportConfig(source=src, out=out, columns=columns, **kw))


@pytest.mark.parametrize("sep", [",", ";", "\t"])
def test_csv_becomes_a_session_log_with_units_and_provenance(tmp_path, sep):
    t, u, y = _csv(tmp_path / "daq.csv", sep)
    summary = _import(tmp_path / "daq.csv", tmp_path / "ext.mcap", time="t_s")
    assert summary["rate_hz"] == pytest.approx(2000.0)
    log = read_log(tmp_path / "ext.mcap")
    df = log.frame()
    assert np.allclose(df["command"].to_numpy(), u) and np.allclose(df["displacement"], y)
    assert df["t_ns"][1] == 500_000
    assert log.units() == {"t_ns": "ns", "command": "N", "displacement": "um"}
    src = log.session["source"]
    assert src["sha256"] == sha256_file(tmp_path / "daq.csv")
    assert src["columns"] == {"command": "force_n", "displacement": "pos_um"}


def test_parquet_with_rate_and_explicit_units(tmp_path):
    t, u, y = _record()
    pl.DataFrame({"u": u, "y": y}).write_parquet(tmp_path / "x.parquet")
    _import(tmp_path / "x.parquet", tmp_path / "x.mcap", rate_hz=2000.0,
            columns={"command": "u", "displacement": "y"}, units={"u": "mA", "y": "nm"})
    log = read_log(tmp_path / "x.mcap")
    assert log.units()["command"] == "mA" and log.frame().height == t.size


def test_matlab_structure_with_time(tmp_path):
    t, u, y = _record()
    savemat(tmp_path / "sim.mat", {"ans": {"time": t, "signals": {"values": np.column_stack([u, y])}}})
    _import(tmp_path / "sim.mat", tmp_path / "sim.mcap", time="ans.time",
            columns={"command": "ans.signals.values[0]", "displacement": "ans.signals.values[1]"},
            units={"ans.signals.values[0]": "V", "ans.signals.values[1]": "um"})
    df = read_log(tmp_path / "sim.mcap").frame()
    assert np.allclose(df["displacement"].to_numpy(), y)


def test_bad_rows_are_named(tmp_path):
    t, u, y = _record()
    u[100] = np.nan
    pl.DataFrame({"t_s": t, "force_n": u, "pos_um": y}).write_csv(tmp_path / "nan.csv")
    with pytest.raises(LogFormatError, match=r"row 100 \(line 102.*'force_n' is nan"):
        _import(tmp_path / "nan.csv", tmp_path / "a.mcap", time="t_s")
    t2 = t.copy()
    t2[200], t2[201] = t2[201], t2[200]
    pl.DataFrame({"t_s": t2, "force_n": _record()[1], "pos_um": y}).write_csv(tmp_path / "back.csv")
    with pytest.raises(LogFormatError, match=r"row 201 .*time goes backwards"):
        _import(tmp_path / "back.csv", tmp_path / "b.mcap", time="t_s")
    t3 = t.copy()
    t3[50] = t3[49]
    pl.DataFrame({"t_s": t3, "force_n": _record()[1], "pos_um": y}).write_csv(tmp_path / "dup.csv")
    with pytest.raises(LogFormatError, match=r"row 50 .*time repeats"):
        _import(tmp_path / "dup.csv", tmp_path / "c.mcap", time="t_s")
    assert not any((tmp_path / f).exists() for f in ("a.mcap", "b.mcap", "c.mcap"))


def test_values_whose_square_overflows_and_times_beyond_the_clock_are_named(tmp_path):
    t, u, y = _record()
    y[321] = 1e305  # its square overflows float64: the dataset statistics would crash
    pl.DataFrame({"t_s": t, "force_n": u, "pos_um": y}).write_csv(tmp_path / "big.csv")
    with pytest.raises(LogFormatError, match=r"row 321 \(line 323.*'pos_um' is 1e\+305, beyond"):
        _import(tmp_path / "big.csv", tmp_path / "a.mcap", time="t_s")
    y[321] = -1e101
    pl.DataFrame({"t_s": t, "force_n": u, "pos_um": y}).write_csv(tmp_path / "big.csv")
    with pytest.raises(LogFormatError, match="row 321"):
        _import(tmp_path / "big.csv", tmp_path / "a.mcap", time="t_s")
    t2 = t.copy()
    t2[-1] = 1e12  # seconds: 31 700 years, past the int64 nanosecond clock
    pl.DataFrame({"t_s": t2, "force_n": u, "pos_um": 0.1 * u}).write_csv(tmp_path / "far.csv")
    with pytest.raises(LogFormatError, match=r"row 3999 .*nanosecond clock.*--time-unit"):
        _import(tmp_path / "far.csv", tmp_path / "b.mcap", time="t_s")
    with pytest.raises(ConfigError, match="up to 1e9"):
        _import(tmp_path / "far.csv", tmp_path / "c.mcap", rate_hz=1e12)
    assert not any((tmp_path / f).exists() for f in ("a.mcap", "b.mcap", "c.mcap"))


def test_missing_column_and_options(tmp_path):
    _csv(tmp_path / "daq.csv")
    with pytest.raises(ConfigError, match="no column 'force'; it has t_s, force_n, pos_um"):
        _import(tmp_path / "daq.csv", tmp_path / "a.mcap", time="t_s",
                columns={"command": "force", "displacement": "pos_um"})
    with pytest.raises(ConfigError, match="either --time COL"):
        _import(tmp_path / "daq.csv", tmp_path / "a.mcap")
    with pytest.warns(UserWarning, match="unit of column 't_s_copy' unknown|unit of column"):
        pl.DataFrame({"a": [1.0, 2.0, 3.0], "b": [1.0, 2.0, 3.0]}).write_csv(tmp_path / "ab.csv")
        _import(tmp_path / "ab.csv", tmp_path / "ab.mcap", rate_hz=10.0,
                columns={"command": "a", "displacement": "b"})


def test_cli_import_with_workspace(tmp_path):
    _csv(tmp_path / "daq.csv")
    ws = tmp_path / "ws"
    proc = run_cli("import", tmp_path / "daq.csv", "--out", "runs/ext.mcap", "--time", "t_s",
                   "--command", "force_n", "--displacement", "pos_um", "--workspace", ws)
    assert "4000 samples" in proc.stdout
    assert (ws / "runs" / "ext.mcap").is_file()
