"""``workbench import``: bring a record made by another system in as a session log.

dSPACE/ControlDesk and Simulink exports, a DAQ script's CSV, a colleague's Parquet, MATLAB
``.mat``: whatever the source, it leaves as an ordinary session log (docs/log-format.md), so
datasets treat every record alike. Any single-input single-output record works: units are the
user's (``--unit COL=UNIT``, else read from a ``_n``/``_um``/``_mm``… suffix of the column name).
Rows are checked on the way in; the first bad one is named.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from workbench.errors import ConfigError, LogFormatError
from workbench.logs import SessionWriter, prepare_output
from workbench.provenance import sha256_file, stamp
from workbench.signals import (COMMAND, DISPLACEMENT, END_EFFECTOR, MAX_ABS_VALUE, REFERENCE,
                               SAMPLE_TOPIC, T_NS)

SUFFIX_UNITS = {"v": "V", "mv": "mV", "kv": "kV", "n": "N", "mn": "mN", "um": "um", "nm": "nm",
                "mm": "mm", "m": "m", "a": "A", "ma": "mA", "deg": "deg", "rad": "rad",
                "pa": "Pa", "w": "W", "pct": "%"}
TIME_UNITS = {"s": 1e9, "ms": 1e6, "us": 1e3, "ns": 1.0}
ROLES = {"command": COMMAND, "displacement": DISPLACEMENT, "reference": REFERENCE,
         "end_effector": END_EFFECTOR}


@dataclass(frozen=True)
class ImportConfig:
    source: Path
    out: Path
    columns: dict[str, str]  # role -> source column (command, displacement, reference, ...)
    time: str | None = None
    time_unit: str = "s"
    rate_hz: float | None = None
    units: dict[str, str] = field(default_factory=dict)  # source column -> unit
    force: bool = False
    also: tuple[Path, ...] = ()  # more files whose columns join the source's (same rows)


def read_table(path: Path) -> dict[str, np.ndarray]:
    """Columns of a CSV/TSV, Parquet or MATLAB file by name (numeric only)."""
    if not path.is_file():
        raise ConfigError(f"{path}: no such file")
    suffix = path.suffix.lower()
    if suffix == ".mat":
        return _read_mat(path)
    try:
        if suffix in (".parquet", ".pq"):
            frame = pl.read_parquet(path)
        else:
            frame = pl.read_csv(path, separator=_separator(path), infer_schema_length=10_000,
                                null_values=["", "NA", "NaN", "nan"])
    except (pl.exceptions.PolarsError, OSError, UnicodeDecodeError) as exc:
        raise LogFormatError(f"{path}: cannot read as {suffix.lstrip('.') or 'CSV'} ({exc})") from exc
    return {name: frame[name].to_numpy() for name in frame.columns}


def _separator(path: Path) -> str:
    with open(path, encoding="utf-8", errors="replace") as f:
        header = f.readline()
    counts = {sep: header.count(sep) for sep in (",", ";", "\t")}
    return max(counts, key=counts.get) if any(counts.values()) else ","


def _read_mat(path: Path) -> dict[str, np.ndarray]:
    from scipy.io import loadmat

    try:
        data = loadmat(path, squeeze_me=True, struct_as_record=False)
    except NotImplementedError as exc:
        raise LogFormatError(f"{path}: MATLAB v7.3 (HDF5) files are not supported; re-save with "
                             "save(..., '-v7') or export CSV") from exc
    except (ValueError, OSError) as exc:
        raise LogFormatError(f"{path}: not a readable MATLAB file ({exc})") from exc
    out: dict[str, np.ndarray] = {}
    for name, value in data.items():
        if not name.startswith("__"):
            _flatten(name, value, out)
    return out


def _flatten(name: str, value: Any, out: dict[str, np.ndarray]) -> None:
    """Simulink/dSPACE structures become dotted names: ``ans.signals.values``, ``X.Y[1].Data``."""
    if hasattr(value, "_fieldnames"):
        for f in value._fieldnames:
            _flatten(f"{name}.{f}", getattr(value, f), out)
    elif isinstance(value, np.ndarray) and value.dtype == object:
        for i, item in enumerate(value.ravel()):
            _flatten(f"{name}[{i}]", item, out)
    elif isinstance(value, np.ndarray) and np.issubdtype(value.dtype, np.number):
        if value.ndim == 1:
            out[name] = value.astype(np.float64)
        elif value.ndim == 2:
            tall = value if value.shape[0] >= value.shape[1] else value.T
            for j in range(tall.shape[1]):
                out[f"{name}[{j}]"] = tall[:, j].astype(np.float64)


def _joined(source: Path, also: tuple[Path, ...]) -> dict[str, np.ndarray]:
    """The source's columns and those of ``also``: records stored one signal per file, as the
    Bouc–Wen benchmark ships them (uval_multisine.mat holds the input, yval_multisine.mat the
    output, one variable each, no time)."""
    table = read_table(source)
    for path in also:
        for name, values in read_table(path).items():
            if name in table:
                raise ConfigError(f"{path}: column {name!r} is also in an earlier file; "
                                  "rename one of them")
            table[name] = values
    return table


def unit_of(column: str, given: dict[str, str]) -> str:
    if column in given:
        return given[column]
    tail = column.rsplit("_", 1)[-1].lower() if "_" in column else ""
    return SUFFIX_UNITS.get(tail, "")


def _column(table: dict[str, np.ndarray], name: str, path: Path) -> np.ndarray:
    if name not in table:
        known = ", ".join(list(table)[:20])
        raise ConfigError(f"{path}: no column {name!r}; it has {known}")
    values = table[name]
    if not np.issubdtype(values.dtype, np.number):
        raise LogFormatError(f"{path}: column {name!r} is not numeric")
    return values.astype(np.float64)


def _check_rows(path: Path, columns: dict[str, np.ndarray], t_ns: np.ndarray | None) -> None:
    """Name the first row that is not finite, or where time fails to increase."""
    first_bad: tuple[int, str] | None = None
    for name, values in columns.items():
        bad = np.flatnonzero(~(np.abs(values) <= MAX_ABS_VALUE))  # NaN fails the comparison
        if bad.size and (first_bad is None or bad[0] < first_bad[0]):
            value = values[bad[0]]
            beyond = f", beyond the ±{MAX_ABS_VALUE:g} a channel may hold" \
                if np.isfinite(value) else ""
            first_bad = (int(bad[0]), f"column {name!r} is {value}{beyond}")
    if t_ns is not None:
        back = np.flatnonzero(np.diff(t_ns) <= 0)
        if back.size and (first_bad is None or back[0] + 1 < first_bad[0]):
            k = int(back[0]) + 1
            what = "repeats" if t_ns[k] == t_ns[k - 1] else "goes backwards"
            first_bad = (k, f"time {what} ({t_ns[k - 1] * 1e-9:.9g} s then {t_ns[k] * 1e-9:.9g} s)")
    if first_bad is not None:
        row, what = first_bad
        raise LogFormatError(f"{path}: row {row} (line {row + 2} of a CSV with a header): {what}; "
                             "fix or remove that row")


def _nanoseconds(path: Path, column: str, t: np.ndarray, scale: float) -> np.ndarray:
    """Times since the first row on the integer-nanosecond clock of every log."""
    since = (t - t[0]) * scale
    far = np.flatnonzero(np.abs(since) > 2.0**62)
    if far.size:
        raise LogFormatError(f"{path}: row {far[0]} (line {far[0] + 2} of a CSV with a "
                             f"header): {column} is {t[far[0]]:g}, {since[far[0]] * 1e-9:.3g} s "
                             "after the first row — more than a log's nanosecond clock holds; "
                             "check --time-unit")
    return np.round(since).astype(np.int64)


def import_record(config: ImportConfig) -> dict[str, Any]:
    """Convert ``config.source`` into the session log ``config.out``; returns a summary."""
    if "command" not in config.columns or "displacement" not in config.columns:
        raise ConfigError("import needs --command COL and --displacement COL")
    if (config.time is None) == (config.rate_hz is None):
        raise ConfigError("give either --time COL (a time column) or --rate HZ (uniform samples)")
    if config.time_unit not in TIME_UNITS:
        raise ConfigError(f"--time-unit must be one of {', '.join(TIME_UNITS)}")
    table = _joined(config.source, config.also)
    data = {role: _column(table, col, config.source) for role, col in config.columns.items()}
    lengths = {role: v.size for role, v in data.items()}
    n = lengths["command"]
    if n == 0:
        raise LogFormatError(f"{config.source}: no rows")
    if len(set(lengths.values())) > 1:
        raise LogFormatError(f"{config.source}: columns differ in length {lengths}")
    if config.time is not None:
        t = _column(table, config.time, config.source)
        _check_rows(config.source, {config.time: t, **{config.columns[r]: v for r, v in
                                                       data.items()}}, None)
        t_ns = _nanoseconds(config.source, config.time, t, TIME_UNITS[config.time_unit])
        _check_rows(config.source, {}, t_ns)
        period = float(np.median(np.diff(t_ns))) if n > 1 else math.nan
        rate = 1e9 / period if n > 1 else math.nan
    else:
        if not (math.isfinite(config.rate_hz) and 0 < config.rate_hz <= 1e9):
            raise ConfigError(f"--rate must be a positive number of Hz up to 1e9 (a log's clock "
                              f"counts nanoseconds), got {config.rate_hz}")
        if n / config.rate_hz > 2.0**62 * 1e-9:
            raise ConfigError(f"--rate {config.rate_hz:g} Hz: {n} rows span more time than a "
                              "log's nanosecond clock holds; check the rate")
        _check_rows(config.source, {config.columns[r]: v for r, v in data.items()}, None)
        rate = config.rate_hz
        t_ns = np.round(np.arange(n) * (1e9 / rate)).astype(np.int64)
    channels = [T_NS] + [dataclasses.replace(ROLES[role], unit=unit_of(col, config.units),
                                             description=f"imported from column {col!r}")
                         for role, col in config.columns.items()]
    for c in channels[1:]:
        if not c.unit:
            warnings.warn(f"unit of column {config.columns[c.name]!r} unknown; pass "
                          f"--unit {config.columns[c.name]}=UNIT", stacklevel=2)
    prepare_output(config.out, force=config.force)
    session = {
        "kind": "import", "rate_hz": rate,
        "plant": {"spec": "import", "kind": "external", "name": config.source.name,
                  "simulated": False},
        "source": {"path": str(config.source.resolve()), "sha256": sha256_file(config.source),
                   "also": [{"path": str(p.resolve()), "sha256": sha256_file(p)}
                            for p in config.also],
                   "bytes": config.source.stat().st_size, "format": config.source.suffix.lstrip("."),
                   "columns": dict(config.columns), "time": config.time,
                   "time_unit": config.time_unit if config.time else None},
        "units": {c.name: c.unit for c in channels},
        **stamp(),
    }
    block = {T_NS.name: t_ns, **data}
    with SessionWriter(config.out, session=session, force=config.force,
                       streams={SAMPLE_TOPIC: tuple(channels)}) as log:
        for start in range(0, n, 10_000):
            log.write(SAMPLE_TOPIC, {k: v[start:start + 10_000] for k, v in block.items()})
    return {"out": str(config.out), "samples": n, "rate_hz": rate,
            "duration_s": float(t_ns[-1]) * 1e-9, "units": session["units"],
            "sha256": session["source"]["sha256"]}
