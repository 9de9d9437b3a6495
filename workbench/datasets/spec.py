"""How a dataset version is built: `BuildConfig`, from the command line or a committed TOML.

A committed ``datasets/NAME.toml``::

    name = "p753-id"
    sources = ["runs/train.mcap", "runs/more.mcap"]
    split = [0.7, 0.15, 0.15]      # train, validation, test: contiguous, never shuffled
    split_by = "segment"           # or "log": whole logs go to one split each
    resample_hz = 10000            # optional
    segments = ["0:10", "12:"]     # optional: seconds from each log's start
    columns = ["command", "displacement"]   # optional: default, every column all logs share
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from workbench.errors import ConfigError

NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")
SPLITS = ("train", "val", "test")
REQUIRED = ("command", "displacement")


@dataclass(frozen=True)
class BuildConfig:
    """What a dataset version is built from and how, checked on construction
    (`ConfigError` naming the option).

    Attributes
    ----------
    name : str
        The dataset's name (`check_name`); versions are ``NAME@vN``.
    sources : tuple of str
        Session logs, relative to the workspace or absolute.
    split : tuple of float
        Train, validation and test fractions, each ≥ 0, summing to 1, train > 0.
    split_by : str
        ``"segment"``: every segment is cut contiguously into the three splits; ``"log"``:
        the fractions count whole logs, in the order given.
    resample_hz : float or None
        The rate to resample every log onto, Hz; None keeps the logs' own (common) rate.
    segments : tuple of (float, float or None)
        ``(start_s, end_s)`` stretches of each log to keep, s from its first sample;
        ``end_s`` None runs to the end; empty keeps whole logs.
    columns : tuple of str or None
        The columns to keep (must include ``command`` and ``displacement``); None: every
        column all sources share.
    allow_truncated : bool
        Use what was recovered from a log cut short instead of refusing it.
    """

    name: str
    sources: tuple[str, ...]
    split: tuple[float, float, float] = (0.7, 0.15, 0.15)
    split_by: str = "segment"
    resample_hz: float | None = None
    segments: tuple[tuple[float, float | None], ...] = ()
    columns: tuple[str, ...] | None = None
    allow_truncated: bool = False

    def __post_init__(self) -> None:
        check_name(self.name)
        if not self.sources:
            raise ConfigError(f"dataset {self.name}: no sources; give --from LOG at least once")
        if len(self.split) != 3 or any(not math.isfinite(f) or f < 0 for f in self.split):
            raise ConfigError(f"--split needs three fractions ≥ 0 (train,val,test), got {self.split}")
        if abs(sum(self.split) - 1.0) > 1e-9 or self.split[0] <= 0:
            raise ConfigError(f"--split fractions must sum to 1 with train > 0, got {self.split}")
        if self.split_by not in ("segment", "log"):
            raise ConfigError(f"split_by must be 'segment' or 'log', got {self.split_by!r}")
        if self.resample_hz is not None and not (math.isfinite(self.resample_hz)
                                                 and self.resample_hz > 0):
            raise ConfigError(f"--resample must be a positive rate in Hz, got {self.resample_hz}")
        for start, end in self.segments:
            if not (math.isfinite(start) and start >= 0 and (end is None or (
                    math.isfinite(end) and end > start))):
                raise ConfigError(f"--segment {start}:{end if end is not None else ''} must "
                                  "satisfy 0 ≤ START < END, in seconds")
        if self.columns is not None:
            missing = [c for c in REQUIRED if c not in self.columns]
            if missing:
                raise ConfigError(f"columns must include {', '.join(missing)}")

    def recipe(self) -> dict[str, Any]:
        """What determines the data, apart from the sources' bytes (their paths do not)."""
        return {"split": list(self.split), "split_by": self.split_by,
                "resample_hz": self.resample_hz, "segments": [list(s) for s in self.segments],
                "columns": list(self.columns) if self.columns else None,
                "allow_truncated": self.allow_truncated}


def check_name(name: str) -> str:
    """``name`` if it is a valid dataset name (letters, digits, ``_-.``), else `ConfigError`."""
    if not NAME.match(name or ""):
        raise ConfigError(f"dataset name {name!r}: use letters, digits, '_', '-', '.' "
                          "(no '@' or '/')")
    return name


def parse_split(text: str) -> tuple[float, float, float]:
    """``"0.7,0.15,0.15"`` -> (train, val, test) fractions; `BuildConfig` checks their sum."""
    try:
        parts = tuple(float(p) for p in text.split(","))
    except ValueError:
        raise ConfigError(f"--split {text!r}: expected three fractions, e.g. 0.7,0.15,0.15") from None
    if len(parts) != 3:
        raise ConfigError(f"--split {text!r}: expected three fractions, e.g. 0.7,0.15,0.15")
    return parts


def parse_segment(text: str) -> tuple[float, float | None]:
    """``"START:END"`` in seconds -> ``(start_s, end_s)``; an empty START is 0, an empty END
    is None (to the log's end): ``"2:12"`` -> (2.0, 12.0), ``"5:"`` -> (5.0, None)."""
    start, sep, end = str(text).partition(":")
    try:
        if not sep:
            raise ValueError
        return float(start) if start else 0.0, float(end) if end else None
    except ValueError:
        raise ConfigError(f"--segment {text!r}: expected START:END in seconds, e.g. 2:12 or 5:") from None


def load_toml(path: Path) -> BuildConfig:
    """The `BuildConfig` of a committed ``datasets/NAME.toml`` (keys as in the module
    docstring; ``name`` defaults to the file's stem); `ConfigError` names the file and key."""
    try:
        doc = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such dataset spec") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: invalid TOML ({exc})") from exc
    known = {"name", "sources", "split", "split_by", "resample_hz", "segments", "columns",
             "allow_truncated"}
    unknown = sorted(set(doc) - known)
    if unknown:
        raise ConfigError(f"{path}: unknown key(s) {', '.join(unknown)}; known: "
                          f"{', '.join(sorted(known))}")
    try:
        return BuildConfig(
            name=doc.get("name", path.stem), sources=tuple(doc.get("sources", ())),
            split=tuple(doc.get("split", (0.7, 0.15, 0.15))),
            split_by=doc.get("split_by", "segment"), resample_hz=doc.get("resample_hz"),
            segments=tuple(parse_segment(s) for s in doc.get("segments", ())),
            columns=tuple(doc["columns"]) if "columns" in doc else None,
            allow_truncated=bool(doc.get("allow_truncated", False)))
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from exc
