"""Build a dataset version from session logs, one log at a time.

Peak memory follows the largest single log, not the number of logs: each source is loaded,
checked, resampled, cut into segments and splits, written as Parquet parts and released before
the next one; normalisation statistics accumulate on the way.
"""

from __future__ import annotations

import hashlib
import json
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from workbench.datasets.sources import Source, check_spacing, load_source
from workbench.datasets.spec import SPLITS, BuildConfig
from workbench.datasets.store import FORMAT, Store, VersionRef
from workbench.errors import ConfigError, LogFormatError
from workbench.logs import log_columns
from workbench.provenance import sha256_file, software
from workbench.workspace import Workspace


@dataclass
class BuildResult:
    """What `create` did: the version (``ref``), whether it was built now (``created``;
    False when an identical version already existed) and its manifest."""

    ref: VersionRef
    created: bool
    manifest: dict[str, Any]


def fingerprint(config: BuildConfig, source_hashes: list[str]) -> str:
    """SHA-256 (hex) of what determines a version's data: the dataset format, the sources'
    SHA-256 hashes in order and `BuildConfig.recipe` (not the sources' paths)."""
    doc = {"format": FORMAT, "sources": source_hashes, "recipe": config.recipe()}
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()


def create(config: BuildConfig, workspace: Workspace, *,
           on_source: Callable[[int, int, Path], None] | None = None) -> BuildResult:
    """Build (or find) the version of ``config``; identical inputs return the existing one.

    Parameters
    ----------
    config : BuildConfig
        The sources and the recipe.
    workspace : Workspace
        Where the sources are read and ``datasets/`` is written.
    on_source : callable, optional
        Called as ``on_source(index, count, path)`` before each log is loaded (progress).

    Returns
    -------
    BuildResult
        The version and its manifest (rate in Hz, columns with units, per-column statistics
        ``mean``/``std``/``min``/``max`` of the train split in each column's unit, segments).
    """
    paths = [workspace.input(s) for s in config.sources]
    for p in paths:
        if not p.is_file():
            raise ConfigError(f"{p}: no such session log")
    hashes = [sha256_file(p) for p in paths]
    _refuse_duplicates(config.sources, paths, hashes)
    store = Store(workspace)
    digest = fingerprint(config, hashes)
    found = store.find(config.name, digest)
    if found is not None:
        return BuildResult(found, False, store.manifest(found))
    columns = _columns(config, paths)
    root_existed = store.root.is_dir()
    staged = store.staging(config.name)
    try:
        manifest = _Builder(config, workspace, columns, staged).run(paths, hashes, on_source)
        manifest["fingerprint"] = digest
        ref, created = store.publish(config.name, staged, manifest)
    except BaseException:
        store.discard(staged, root_existed=root_existed)
        raise
    return BuildResult(ref, created, store.manifest(ref))


def _refuse_duplicates(given: tuple[str, ...], paths: list[Path], hashes: list[str]) -> None:
    """The same log twice (by path, or by content under two names) would count its rows twice
    and put them in two splits at once: refuse, naming both."""
    seen: dict[str, int] = {}
    for i, digest in enumerate(hashes):
        if digest in seen:
            j = seen[digest]
            how = "is given twice" if paths[i].resolve() == paths[j].resolve() else \
                f"has the same bytes as {given[j]} (SHA-256 {digest[:12]}…)"
            raise ConfigError(f"source {given[i]} {how}: its rows would count twice; give "
                              "each log once")
        seen[digest] = i


def _columns(config: BuildConfig, paths: list[Path]) -> list[str]:
    """The requested columns, or every column all sources share (schemas only: cheap)."""
    per_source = {p: [c.name for c in log_columns(p)][1:] for p in paths}
    if config.columns:
        for p, names in per_source.items():
            for c in config.columns:
                if c not in names:
                    raise LogFormatError(f"{p}: no channel {c!r} (it has {', '.join(names)})")
        return list(config.columns)
    first = per_source[paths[0]]
    shared = [c for c in first if all(c in names for names in per_source.values())]
    return shared


class _Stats:
    def __init__(self, names: list[str]):
        self.names = names
        self.n = 0
        self.sum = np.zeros(len(names))
        self.sumsq = np.zeros(len(names))
        self.min = np.full(len(names), np.inf)
        self.max = np.full(len(names), -np.inf)

    def add(self, part: dict[str, np.ndarray]) -> None:
        m = part[self.names[0]].size
        self.n += m
        for i, name in enumerate(self.names):
            x = part[name]
            total = float(x.sum())
            mean = total / m  # shift by the part's mean: sums of squares stay accurate
            self.sum[i] += total
            self.sumsq[i] += float(np.dot(x - mean, x - mean)) + m * mean**2
            self.min[i] = min(self.min[i], float(x.min()))
            self.max[i] = max(self.max[i], float(x.max()))

    def result(self) -> dict[str, dict[str, float]]:
        mean = self.sum / max(self.n, 1)
        var = np.maximum(self.sumsq / max(self.n, 1) - mean**2, 0.0)
        return {n: {"mean": float(mean[i]), "std": float(np.sqrt(var[i])),
                    "min": float(self.min[i]), "max": float(self.max[i])}
                for i, n in enumerate(self.names)}


class _Builder:
    def __init__(self, config: BuildConfig, ws: Workspace, columns: list[str], staged: Path):
        self.config, self.ws, self.columns, self.staged = config, ws, columns, staged
        self.period_ns: float | None = None
        self.units: dict[str, str] = {}
        self.roles: dict[str, str] = {}
        self.sources: list[dict[str, Any]] = []
        self.segments: list[dict[str, Any]] = []
        self.stats = _Stats(columns)

    def run(self, paths, hashes, on_source) -> dict[str, Any]:
        split_of_log = _log_splits(self.config, len(paths))
        for i, (path, digest) in enumerate(zip(paths, hashes)):
            if on_source is not None:
                on_source(i, len(paths), path)
            source = load_source(path, allow_truncated=self.config.allow_truncated)
            self._add(i, source, digest, split_of_log[i] if split_of_log else None)
            del source
        rows = {s: sum(p["rows"] for p in self.segments if p["split"] == s) for s in SPLITS}
        if rows["train"] == 0:
            raise ConfigError("the build left no training rows; widen --segment or the split")
        return {
            "format": FORMAT, "created_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
            "build": {"sources": list(self.config.sources), **self.config.recipe()},
            "sources": self.sources, "rate_hz": 1e9 / self.period_ns, "period_ns": self.period_ns,
            "columns": [{"name": "t_ns", "unit": "ns", "role": "time", "dtype": "int64"}]
            + [{"name": c, "unit": self.units[c], "role": self.roles.get(c, ""),
                "dtype": "float64"} for c in self.columns],
            "splits": {s: {"rows": rows[s], "segments": [p["id"] for p in self.segments
                                                         if p["split"] == s]} for s in SPLITS},
            "segments": self.segments,
            "statistics": {"split": "train", "columns": self.stats.result()},
            "software": software(),
        }

    def _add(self, index: int, source: Source, digest: str, whole_split: str | None) -> None:
        resampling = self.config.resample_hz is not None
        check_spacing(source, resampling=resampling)
        self._check_units(source)
        data = {c: source.columns[c] for c in ["t_ns", *self.columns]}
        period = source.period_ns
        if resampling:
            data, period = _resample(data, source, self.config.resample_hz)
        if self.period_ns is None:
            self.period_ns = period
        elif abs(period - self.period_ns) > 1e-6 * self.period_ns:
            raise LogFormatError(
                f"mixed sample rates: {self.sources[0]['path']} at {1e9 / self.period_ns:g} Hz, "
                f"{source.path} at {1e9 / period:g} Hz; pass --resample HZ")
        self.sources.append({"path": self.ws.relative(source.path), "sha256": digest,
                             "bytes": source.path.stat().st_size, "rows": source.rows,
                             "rate_hz": source.rate_hz, "complete": source.complete,
                             "session": source.session})
        for lo, hi in _segment_rows(self.config, data["t_ns"], source.path):
            for split, a, b in _split_rows(self.config, lo, hi, whole_split):
                self._write(index, split, {k: v[a:b] for k, v in data.items()})

    def _check_units(self, source: Source) -> None:
        for c in self.columns:
            unit = source.units.get(c, "")
            if c in self.units and self.units[c] != unit:
                raise LogFormatError(f"{source.path}: channel {c!r} is in {unit!r}, earlier "
                                     f"sources in {self.units[c]!r}; convert before combining")
            self.units[c] = unit
            self.roles.setdefault(c, source.roles.get(c, ""))

    def _write(self, source: int, split: str, part: dict[str, np.ndarray]) -> None:
        if part["t_ns"].size < 2:
            return
        seg = len(self.segments)
        rel = f"data/split={split}/part-{seg:05d}.parquet"
        path = self.staged / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        frame = pl.DataFrame({**part, "segment": np.full(part["t_ns"].size, seg, np.int32),
                              "source": np.full(part["t_ns"].size, source, np.int32)})
        frame.write_parquet(path, compression="zstd", statistics=True)
        if split == "train":
            self.stats.add(part)
        written = path.read_bytes()
        self.segments.append({"id": seg, "source": source, "split": split, "file": rel,
                              "rows": int(part["t_ns"].size), "start_ns": int(part["t_ns"][0]),
                              "end_ns": int(part["t_ns"][-1]),
                              "sha256": hashlib.sha256(written).hexdigest(),
                              "crc32": zlib.crc32(written)})


def _log_splits(config: BuildConfig, n_logs: int) -> list[str] | None:
    """--split-by log: fractions count logs, in the order given (train, then val, then test)."""
    if config.split_by != "log":
        return None
    _, f_val, f_test = config.split
    n_val = max(1, round(f_val * n_logs)) if f_val > 0 else 0
    n_test = max(1, round(f_test * n_logs)) if f_test > 0 else 0
    n_train = n_logs - n_val - n_test
    if n_train < 1:
        raise ConfigError(f"--split-by log with {n_logs} log(s) cannot fill train, validation and "
                          f"test as {config.split}; give more logs or a split such as 1,0,0")
    return ["train"] * n_train + ["val"] * n_val + ["test"] * n_test


def _segment_rows(config: BuildConfig, t_ns: np.ndarray, path: Path) -> list[tuple[int, int]]:
    if not config.segments:
        return [(0, t_ns.size)]
    rel = (t_ns - t_ns[0]) * 1e-9
    out = []
    for start, end in config.segments:
        lo = int(np.searchsorted(rel, start - 1e-12))
        hi = t_ns.size if end is None else int(np.searchsorted(rel, end - 1e-12))
        if lo >= t_ns.size or hi - lo < 2:
            raise ConfigError(f"{path}: --segment {start}:{end if end is not None else ''} holds no "
                              f"samples; the log spans 0…{rel[-1]:.3f} s")
        out.append((lo, hi))
    return out


def _split_rows(config: BuildConfig, lo: int, hi: int, whole: str | None):
    if whole is not None:
        return [(whole, lo, hi)]
    n = hi - lo
    cuts = np.round(np.cumsum((0.0, *config.split)) * n).astype(int) + lo
    return [(s, int(cuts[i]), int(cuts[i + 1])) for i, s in enumerate(SPLITS)
            if cuts[i + 1] > cuts[i]]


def _resample(data: dict[str, np.ndarray], source: Source, rate_hz: float):
    """Onto a uniform grid at ``rate_hz``: polyphase (anti-aliased) when the source is uniform
    and an integer multiple of the target rate, linear interpolation otherwise."""
    period = 1e9 / rate_hz
    t = data["t_ns"]
    ratio = period / source.period_ns
    if source.uniform and abs(ratio - round(ratio)) < 1e-9 and round(ratio) >= 1:
        q = int(round(ratio))
        if q == 1:
            return data, source.period_ns
        from scipy.signal import resample_poly

        out = {"t_ns": t[::q][: -(-t.size // q)]}
        for name, values in data.items():
            if name != "t_ns":
                out[name] = resample_poly(values, 1, q, padtype="line")[: out["t_ns"].size]
        return out, source.period_ns * q
    grid = np.arange(t[0], t[-1] + 1, period)
    out = {"t_ns": np.round(grid).astype(np.int64)}
    for name, values in data.items():
        if name != "t_ns":
            out[name] = np.interp(grid, t, values)
    return out, period
