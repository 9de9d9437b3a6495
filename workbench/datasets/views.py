"""Training views of a dataset version: lazy splits, NARMAX regressors, sequence windows.

Everything is vectorised over whole segments, and no row or window ever spans two segments
(segments are contiguous stretches of one log, so a lag across them would join unrelated
samples).

Index convention (docs/log-format.md): ``displacement[k]`` is measured at t_k and responds to
``command[k]`` (held over the period ending at t_k) and earlier. The NARMAX regressors follow
eq. 2 of `001_…`: ``y(k) = g[y(k−1) … y(k−na), u(k−nk) … u(k−nk−nb)]`` — note nb + 1 input
terms; `000_…` eq. 1 (``u(k−1) … u(k−nu)``) is nk = 1, nb = nu − 1.
"""

from __future__ import annotations

import hashlib
import io
import zlib
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from workbench.datasets.spec import SPLITS
from workbench.datasets.terms import Segment, _fill, _rows, narx_terms
from workbench.datasets.store import Store, VersionRef
from workbench.errors import ConfigError, LogFormatError
from workbench.workspace import Workspace



@dataclass
class Split:
    """One split of a version; reads its Parquet parts only when iterated, each checked as it
    is read against the checksum its manifest records (``checks``, one per file: the part's
    CRC-32, or its SHA-256 in versions built before CRCs were recorded).

    A CRC-32 catches any accidental change and any edit short of a deliberate forgery — which
    no checksum in the version itself can catch, since the forger rewrites the manifest too —
    at ten times the speed of SHA-256 (1.2–1.9 GB/s against 0.2 GB/s on the project's 2-core
    VM, which has no SHA instructions), so reading a split stays within noise of an unchecked
    read; `datasets verify` re-hashes every part with SHA-256."""

    name: str
    files: list[Path]
    rows: int
    checks: list[tuple[str, str | int]] | None = None  # ("crc32", int) or ("sha256", hex)

    def segments(self, columns: Sequence[str] | None = None) -> Iterator[Segment]:
        """Each segment of the split, read and checksum-checked one Parquet part at a time.

        Parameters
        ----------
        columns : sequence of str, optional
            The columns to read (default: all).

        Yields
        ------
        dict of str to ndarray
            One contiguous stretch of one log: each column shape (n_rows,), in the unit
            `DatasetVersion.columns` gives (``t_ns`` int64 ns, ``command`` V,
            ``displacement`` µm for a PEA log).
        """
        for i, path in enumerate(self.files):
            data = self._read(path, self.checks[i] if self.checks else None)
            try:
                frame = pl.read_parquet(io.BytesIO(data),
                                        columns=list(columns) if columns else None)
            except (pl.exceptions.PolarsError, OSError) as exc:
                raise LogFormatError(f"{path}: unreadable data file ({exc}); rebuild the "
                                     "version") from exc
            yield {c: frame[c].to_numpy() for c in frame.columns}

    @staticmethod
    def _read(path: Path, check: tuple[str, str | int] | None) -> bytes:
        try:
            data = path.read_bytes()
        except OSError as exc:
            raise LogFormatError(f"{path}: missing data file ({exc.strerror}); `workbench "
                                 "datasets verify` lists what else is missing") from exc
        if check is not None:
            kind, expected = check
            found = zlib.crc32(data) if kind == "crc32" else hashlib.sha256(data).hexdigest()
            if found != expected:
                label = {"crc32": "CRC-32", "sha256": "SHA-256"}[kind]
                raise LogFormatError(f"{path}: changed since the build ({label} mismatch with "
                                     "the manifest); `workbench datasets verify` lists every "
                                     "change — rebuild the version from its sources")
        return data

    def frame(self) -> pl.LazyFrame:
        """All parts as one lazy frame (not hash-checked: `segments` is what models read)."""
        return pl.scan_parquet(self.files) if self.files else pl.LazyFrame()


class DatasetVersion:
    """``DatasetVersion.open("p753id@v2")``: manifest, rate, columns, statistics, splits."""

    def __init__(self, ref: VersionRef, manifest: dict[str, Any]):
        self.ref, self.manifest = ref, manifest

    @classmethod
    def open(cls, ref: str, workspace: Workspace | None = None) -> DatasetVersion:
        """Open ``NAME`` (its latest version) or ``NAME@vN`` in ``workspace`` (default: the
        current one); its manifest is checked against its hash sidecar."""
        store = Store(workspace or Workspace.resolve())
        resolved = store.resolve(ref)
        return cls(resolved, store.manifest(resolved))

    @property
    def id(self) -> str:
        """``NAME@vN``."""
        return self.ref.id

    @property
    def rate_hz(self) -> float:
        """The sample rate of every segment, Hz."""
        return self.manifest["rate_hz"]

    @property
    def columns(self) -> dict[str, str]:
        """Column name -> unit (``t_ns``: ``ns``, ``command``: ``V``, ``displacement``: ``um``)."""
        return {c["name"]: c["unit"] for c in self.manifest["columns"]}

    @property
    def statistics(self) -> dict[str, dict[str, float]]:
        """Column name -> ``mean``, ``std``, ``min``, ``max`` over the train split, in the
        column's unit (what models normalise with)."""
        return self.manifest["statistics"]["columns"]

    def split(self, name: str) -> Split:
        """The ``train``, ``val`` or ``test`` split (lazy: nothing is read yet)."""
        if name not in SPLITS:
            raise ConfigError(f"split {name!r}: choose one of {', '.join(SPLITS)}")
        parts = [p for p in self.manifest["segments"] if p["split"] == name]
        return Split(name, [self.ref.path / p["file"] for p in parts],
                     sum(p["rows"] for p in parts),
                     [("crc32", p["crc32"]) if "crc32" in p else ("sha256", p["sha256"])
                      for p in parts])


def narx(split: Split, *, output: str = "displacement", inputs: Sequence[str] = ("command",),
         na: int, nb: int, nk: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """One-step NARMAX training pairs: X (rows, na + len(inputs)·(nb+1)), y (rows,).

    Parameters
    ----------
    split : Split
        The split to read; rows never span two segments.
    output, inputs : str, sequence of str
        Column names of y and of the u's.
    na, nb, nk : int
        Output lags, input lags beyond the delay, and the input delay, samples
        (`narx_terms`, `001_…` eq. 2).

    Returns
    -------
    X : ndarray, shape (rows, na + len(inputs) * (nb + 1))
        Regressors in `narx_terms` order, in the columns' units (µm, V), not normalised.
    y : ndarray, shape (rows,)
        The output y(k), in its unit.
    """
    terms = [(output, 0)] + narx_terms(output=output, inputs=inputs, na=na, nb=nb, nk=nk)
    return _stack(split, terms, 1)


def multistep(split: Split, *, output: str = "displacement", inputs: Sequence[str] = ("command",),
              na: int, nb: int, horizon: int, nk: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Multi-step pairs of `000_…` eq. 2: from y(k) … y(k−na+1) and the commands
    u(k+horizon−nk) … u(k+1−nk−nb) (the presumed future ones included), the targets
    y(k+1) … y(k+horizon). Shapes: X (rows, na + len(inputs)·(horizon+nb)), Y (rows, horizon).
    """
    if horizon < 1:
        raise ConfigError(f"horizon must be ≥ 1, got {horizon}")
    targets = [(output, -h) for h in range(1, horizon + 1)]
    terms = [(output, i) for i in range(na)]
    for name in inputs:
        terms += [(name, nk - h) for h in range(horizon, -nb, -1)]
    return _stack(split, targets + terms, horizon)


def inverse_roles(inputs: Sequence[str] = ("command",), output: str = "displacement"):
    """The swapped roles of an inverse (feedforward) model: displacement in, command out."""
    if len(inputs) != 1:
        raise ConfigError("an inverse model needs a single-input single-output record")
    return {"output": inputs[0], "inputs": (output,)}


def windows(split: Split, *, inputs: Sequence[str], outputs: Sequence[str], length: int,
            burn_in: int = 0, stride: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Sequence windows for recurrent models: U (n, burn_in + length, len(inputs)) and
    Y (n, burn_in + length, len(outputs)); the first ``burn_in`` steps warm the state up and
    are not scored. ``stride`` defaults to ``length`` (windows tile each segment)."""
    total = burn_in + length
    stride = stride or length
    if length < 1 or burn_in < 0 or stride < 1:
        raise ConfigError(f"need length ≥ 1, burn_in ≥ 0, stride ≥ 1; got {length}, "
                          f"{burn_in}, {stride}")
    us, ys = [], []
    for seg in split.segments([*inputs, *outputs]):
        n = seg[inputs[0]].size
        if n < total:
            continue
        starts = np.arange(0, n - total + 1, stride)
        idx = starts[:, None] + np.arange(total)[None, :]
        us.append(np.stack([seg[c][idx] for c in inputs], axis=-1))
        ys.append(np.stack([seg[c][idx] for c in outputs], axis=-1))
    if not us:
        raise ConfigError(f"split {split.name!r} has no segment of {total} samples "
                          f"(burn-in {burn_in} + length {length})")
    return np.concatenate(us), np.concatenate(ys)


def _stack(split: Split, terms: list[tuple[str, int]], n_targets: int):
    names = sorted({name for name, _ in terms})
    segments = list(split.segments(names))
    sizes = [_rows(seg, terms) for seg in segments]
    if not sum(sizes):
        raise ConfigError(f"split {split.name!r} is too short for these lags")
    out = np.empty((len(terms), sum(sizes)))
    at = 0
    for seg, size in zip(segments, sizes):
        if size:
            _fill(out[:, at:at + size], seg, terms)
            at += size
    targets = out[0] if n_targets == 1 else out[:n_targets].T
    return out[n_targets:].T, targets
