"""Load one session log as dataset material, refusing what would make bad training data.

Each refusal names the file, the channel and the first bad row, and says what to do.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from workbench.datasets.spec import REQUIRED
from workbench.errors import LogFormatError
from workbench.logs import RecoveredLogWarning, read_log
from workbench.signals import MAX_ABS_VALUE

TOLERANCE = 0.01  # sample period may vary by 1 % before a log counts as irregular
GAP = 1.5  # a period this many times the nominal one is a gap


@dataclass
class Source:
    """One session log's ``/samples``, loaded and checked (finite, strictly increasing time).

    Attributes
    ----------
    path : Path
        The log.
    columns : dict of str to ndarray
        Every column, each shape (n_rows,): ``t_ns`` (int64, ns) first, then the channels
        in the units of ``units``.
    units, roles : dict of str to str
        Each column's unit (``V``, ``um``, …) and `workbench.signals.Role` value.
    period_ns : float
        The nominal (median) sample period, ns; NaN for a single row.
    uniform : bool
        Every period lies within `TOLERANCE` of ``period_ns``.
    session : dict
        The log's session record.
    complete : bool
        False for a log cut short (only loaded with ``allow_truncated``).
    """

    path: Path
    columns: dict[str, np.ndarray]  # t_ns first
    units: dict[str, str]
    roles: dict[str, str]
    period_ns: float  # nominal (median) sample period
    uniform: bool
    session: dict[str, Any]
    complete: bool

    @property
    def rate_hz(self) -> float:
        """The nominal sample rate, Hz."""
        return 1e9 / self.period_ns

    @property
    def rows(self) -> int:
        """Samples in the log."""
        return self.columns["t_ns"].size


def load_source(path: Path, *, allow_truncated: bool) -> Source:
    """Load ``path`` as a `Source`, refusing (`LogFormatError` naming the file, channel and
    first bad row) a log that is empty, lacks ``command`` or ``displacement``, holds a
    non-finite or out-of-range value, or whose time stamps do not increase strictly; a
    truncated log is refused unless ``allow_truncated`` (then it warns)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", RecoveredLogWarning)
        log = read_log(path, topics={"/samples"})
    if not log.complete:
        note = caught[0].message if caught else f"{path} has no footer"
        if not allow_truncated:
            raise LogFormatError(f"{path}: truncated log ({note}); re-acquire it, or pass "
                                 "--allow-truncated to use what was recovered")
        warnings.warn(RecoveredLogWarning(str(note)), stacklevel=2)
    if "/samples" not in log.topics:
        raise LogFormatError(f"{path}: no /samples topic; is it a workbench session log?")
    topic = log.topics["/samples"]
    frame = log.frame()
    if frame.height == 0:
        raise LogFormatError(f"{path}: empty log (no samples)")
    for name in REQUIRED:
        if name not in frame.columns:
            raise LogFormatError(f"{path}: no channel {name!r} (it has "
                                 f"{', '.join(frame.columns[1:])}); a dataset needs "
                                 f"{' and '.join(REQUIRED)}")
    columns = {name: frame[name].to_numpy() for name in frame.columns}
    _check_finite(path, columns)
    t = columns["t_ns"]
    _check_monotonic(path, t)
    period, uniform = _period(t)
    return Source(path, columns, {c.name: c.unit for c in topic.columns},
                  {c.name: c.role for c in topic.columns}, period, uniform, log.session,
                  log.complete)


def _check_finite(path: Path, columns: dict[str, np.ndarray]) -> None:
    for name, values in columns.items():
        if name == "t_ns":
            continue
        bad = np.flatnonzero(~(np.abs(values) <= MAX_ABS_VALUE))  # NaN fails the comparison
        if bad.size:
            what = "" if not np.isfinite(values[bad[0]]) else \
                f", beyond the ±{MAX_ABS_VALUE:g} any channel may hold"
            raise LogFormatError(f"{path}: channel {name!r} is {values[bad[0]]} at row "
                                 f"{bad[0]}{what} ({bad.size} such rows); clean the source or "
                                 "cut it out with --segment")


def _check_monotonic(path: Path, t: np.ndarray) -> None:
    dt = np.diff(t)
    bad = np.flatnonzero(dt <= 0)
    if bad.size:
        k = int(bad[0]) + 1
        what = "is repeated" if dt[bad[0]] == 0 else "goes backwards"
        raise LogFormatError(f"{path}: timestamp {what} at row {k} ({t[k - 1]} ns then {t[k]} ns); "
                             "timestamps must increase strictly")


def _period(t: np.ndarray) -> tuple[float, bool]:
    if t.size < 2:
        return math.nan, True
    dt = np.diff(t).astype(np.float64)
    period = float(np.median(dt))
    return period, bool(np.all(np.abs(dt - period) <= TOLERANCE * period))


def check_spacing(source: Source, *, resampling: bool) -> None:
    """Gaps are refused always (interpolating across one invents data); irregular spacing is
    refused unless the build resamples."""
    t = source.columns["t_ns"]
    dt = np.diff(t)
    gaps = np.flatnonzero(dt > GAP * source.period_ns)
    if gaps.size:
        k = int(gaps[0]) + 1
        raise LogFormatError(f"{source.path}: gap of {dt[gaps[0]] * 1e-6:.3f} ms before row {k} "
                             f"(nominal period {source.period_ns * 1e-6:.3f} ms); cut around it "
                             "with --segment START:END")
    if not source.uniform and not resampling:
        k = int(np.flatnonzero(np.abs(dt - source.period_ns) > TOLERANCE * source.period_ns)[0]) + 1
        raise LogFormatError(f"{source.path}: irregular sampling at row {k} (period "
                             f"{dt[k - 1] * 1e-6:.4f} ms, nominal {source.period_ns * 1e-6:.4f} ms); "
                             "pass --resample HZ to interpolate onto a uniform grid")
