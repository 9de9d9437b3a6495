"""Read a session log into polars, recovering what a crash left.

The reader walks the file's records in order (`workbench.logs.records`), so it needs neither
the summary nor the footer: a log cut anywhere yields every complete chunk, reads as
``truncated`` (never ``completed``, whatever its ``session_end`` says), and
`RecoveredLogWarning` says how much was recovered, where the file ends and what was lost.
Format 2 (protobuf blocks) and format 1 (``x-workbench-columns``) logs are both read.
"""

from __future__ import annotations

import json
import math
import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl
from mcap.exceptions import McapError
from mcap.records import Attachment, Channel, Metadata, Schema

from workbench.errors import LogFormatError
from workbench.logs.blocks import BlockLayout, decode_block, layout_from
from workbench.logs.format import (COLUMNS_KEY, END_RECORD, LEGACY_ENCODING, SESSION_RECORD,
                                   Column, decode_legacy_block, parse_legacy_schema)
from workbench.logs.records import NotMcap, RawMessage, RecordWalker
from workbench.signals import SAMPLE_TOPIC


class ColumnBuffer:
    """Growing arrays, one per column, that a topic's blocks are copied into as they are
    decoded. Why not keep the blocks (zero-copy views of the chunks) and join them at the
    end: that keeps every decompressed chunk alive and allocates the columns again, and on
    this VM the first touch of those small buffers' pages cost as much as decoding them; a
    chunk copied out is freed at once and its memory reused, and the columns grow by doubling
    into large allocations (numpy asks for huge pages from 4 MB). A reader reserves the
    rows 1.25 times the file's size could hold (its chunks compress to about 0.85): an
    untouched page of ``np.empty`` costs no memory, and the columns seldom grow."""

    def __init__(self, dtypes: list[np.dtype], capacity: int = 0):
        self.n = 0
        self._arrays = [np.empty(capacity, dtype=dt) for dt in dtypes]

    def append(self, block: list[np.ndarray]) -> None:
        """Copy one block's columns (each (m,)) after the rows held."""
        end = self.n + block[0].size
        if end > self._arrays[0].size:
            capacity = max(end, 2 * self._arrays[0].size, 4096)
            grown = [np.empty(capacity, dtype=a.dtype) for a in self._arrays]
            for new, old in zip(grown, self._arrays):
                new[:self.n] = old[:self.n]
            self._arrays = grown
        for a, values in zip(self._arrays, block):
            a[self.n:end] = values
        self.n = end

    def arrays(self) -> list[np.ndarray]:
        """The rows held, one (n,) view per column."""
        return [a[:self.n] for a in self._arrays]


class RecoveredLogWarning(UserWarning):
    """A log without its footer was read up to its last complete chunk."""


@dataclass
class Topic:
    """One block topic while it is read: its columns and the arrays decoded so far.

    Attributes
    ----------
    name : str
        The topic (``/samples``).
    columns : tuple of Column
        Its columns, ``t_ns`` first.
    layout : BlockLayout or None
        How its protobuf fields map onto the columns; None for a format-1 topic.
    messages : int
        Messages decoded.
    """

    name: str
    columns: tuple[Column, ...]
    layout: BlockLayout | None = field(default=None, repr=False)  # None: format 1
    messages: int = 0
    rows_hint: int = 0  # rows to reserve at the first block (address space, not memory)
    _data: ColumnBuffer | None = field(default=None, repr=False)

    @property
    def samples(self) -> int:
        """Samples decoded so far (rows over every message)."""
        return self._data.n if self._data else 0

    @property
    def arrays(self) -> list[np.ndarray]:
        """The samples decoded so far, one (n,) array per column."""
        if self._data is None:
            return [np.empty(0, dtype=c.dtype) for c in self.columns]
        return self._data.arrays()

    @property
    def last_t_ns(self) -> int | None:
        """The time stamp of the last sample decoded, ns (None before any)."""
        return int(self._data.arrays()[0][-1]) if self.samples else None

    def decode(self, data, path: Path) -> None:
        """Decode one message's ``data`` and keep its columns; ``path`` names it in an error."""
        self.messages += 1
        if self.layout is None:
            block = decode_legacy_block(self.columns, data, where=self._where(path)())
        else:
            block = decode_block(self.layout, data, where=self._where(path))
        if self._data is None:
            self._data = ColumnBuffer([np.dtype(c.dtype) for c in self.columns], self.rows_hint)
        self._data.append(block)

    def _where(self, path: Path):
        return lambda: f"{path} {self.name} message {self.messages}"  # built only for an error


@dataclass
class SessionLog:
    """A session log in memory: metadata, topics and their samples.

    ``complete`` is False when the file lacked its footer (cut short); ``note`` then says what
    was kept and ``loss`` what is known of what was not. ``status`` is the ``session_end``
    status of a complete log, ``truncated`` for a cut one, ``unfinished`` for a complete file
    with no ``session_end`` (a foreign writer's).

    Attributes
    ----------
    path : Path
        The file read.
    session : dict
        The ``workbench.session`` record (plant, parameters, excitation, rates, seed, …);
        empty if the log has none.
    end : dict or None
        The ``workbench.session_end`` summary (``status``, samples per topic, …).
    topics : dict of str to Topic
        The block topics decoded, by name.
    other_topics : dict of str to int
        Topics not decoded (the preview, foreign ones): message counts.
    attachments : dict of str to bytes
        Attachments by name.
    complete : bool
        Whether the file had its footer.
    note, loss
        For a cut file: what was recovered, and what is known of what was lost
        (``unread_bytes``, ``samples_missing``, ``planned_end_s`` in s).
    """

    path: Path
    session: dict[str, Any]
    end: dict[str, Any] | None
    topics: dict[str, Topic]
    other_topics: dict[str, int]
    attachments: dict[str, bytes]
    complete: bool
    note: str | None = None
    loss: dict[str, Any] | None = None

    @property
    def status(self) -> str:
        """``completed``, ``diverged``, ``interrupted``, ``failed``, ``truncated`` or
        ``unfinished`` (see above)."""
        if not self.complete:
            return "truncated"
        return (self.end or {}).get("status", "unfinished")

    def frame(self, topic: str = SAMPLE_TOPIC) -> pl.DataFrame:
        """All samples of ``topic`` as a DataFrame (columns as in the schema).

        Parameters
        ----------
        topic : str
            A block topic of the log (default ``/samples``).

        Returns
        -------
        polars.DataFrame
            One row per sample, shape (n_samples, n_columns): ``t_ns`` (int64, ns since the
            plant's reset) first, then each channel in the unit `units` gives (``command``
            in V, ``displacement`` in µm for a PEA session).
        """
        if topic not in self.topics:
            raise LogFormatError(f"{self.path}: no block topic {topic!r}; it has "
                                 f"{', '.join(self.topics) or 'none'}")
        t = self.topics[topic]
        return pl.DataFrame({c.name: a for c, a in zip(t.columns, t.arrays)})

    @property
    def phases(self) -> dict[str, tuple[int, int]]:
        """The session's phases (``settle``, ``excitation``, ``tracking``, …) by name: the
        first and last sample time of each, ns since the reset, both included."""
        spans = self.session.get("phases_ns") or {}
        return {name: (int(span[0]), int(span[1])) for name, span in spans.items()
                if isinstance(span, (list, tuple)) and len(span) == 2}

    def phase(self, name: str, topic: str = SAMPLE_TOPIC) -> pl.DataFrame:
        """The samples of ``topic`` within phase ``name`` (see `phases`), as `frame` gives them.

        Parameters
        ----------
        name : str
            A phase of this session: ``tracking`` and ``settle`` for a trial, ``excitation``
            and ``settle`` for an acquisition.
        topic : str
            A block topic of the log (default ``/samples``).

        Returns
        -------
        polars.DataFrame
            The rows whose ``t_ns`` lies in the phase's span, shape (n_phase, n_columns).
        """
        phases = self.phases
        if name not in phases:
            raise LogFormatError(f"{self.path}: no phase {name!r}; this "
                                 f"{self.session.get('kind', 'session')} log has "
                                 f"{', '.join(phases) or 'none'}")
        lo, hi = phases[name]
        frame = self.frame(topic)
        return frame.filter((pl.col("t_ns") >= lo) & (pl.col("t_ns") <= hi))

    def units(self, topic: str = SAMPLE_TOPIC) -> dict[str, str]:
        """Column name -> unit (``"ns"``, ``"V"``, ``"um"``, …) of ``topic``."""
        return {c.name: c.unit for c in self.topics[topic].columns}


def read_log(path: str | os.PathLike, *, topics: set[str] | None = None) -> SessionLog:
    """Read ``path``; ``topics`` limits which block topics are decoded (default: all).

    Parameters
    ----------
    path : str or os.PathLike
        A session log (format 1 or 2); a file cut short is read up to its last complete
        chunk, with a `RecoveredLogWarning`.
    topics : set of str, optional
        The block topics to decode (``{"/samples"}``); the others are only counted.

    Returns
    -------
    SessionLog
        Its metadata and samples; ``SessionLog.frame()`` gives a topic as a DataFrame.

    Raises
    ------
    LogFormatError
        The file is missing, not MCAP, or a record is malformed (the message names it).
    """
    path = Path(path)
    try:
        stream = open(path, "rb")
    except FileNotFoundError:
        raise LogFormatError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise LogFormatError(f"{path} is a directory, not a session log") from None
    except OSError as exc:
        raise LogFormatError(f"{path}: cannot open ({exc.strerror})") from exc
    with stream:
        return _read(path, stream, topics)


@dataclass
class _State:
    path: Path
    wanted: set[str] | None
    size: int = 0  # the file's, bytes
    schemas: dict[int, Schema] = field(default_factory=dict)
    by_channel: dict[int, Topic] = field(default_factory=dict)
    other: dict[int, str] = field(default_factory=dict)
    other_counts: dict[str, int] = field(default_factory=dict)
    topics: dict[str, Topic] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    attachments: dict[str, bytes] = field(default_factory=dict)


def _read(path: Path, stream, wanted: set[str] | None) -> SessionLog:
    state, failure = _State(path, wanted), None
    walker = RecordWalker(stream, keep=state.by_channel)  # grows as channels are registered
    state.size = walker.size
    try:
        for record in walker:
            _take(state, record)
    except NotMcap as exc:
        raise LogFormatError(f"{path}: not an MCAP session log ({exc})") from None
    except McapError as exc:
        failure = exc
    for channel_id, n in walker.skipped.items():
        if channel_id in state.other:
            name = state.other[channel_id]
            state.other_counts[name] = state.other_counts.get(name, 0) + n
    session = _session(path, state.metadata)
    end = _end(state.metadata)
    log = SessionLog(path, session, end, state.topics, state.other_counts, state.attachments,
                     walker.complete)
    if not walker.complete:
        log.loss = _loss(log, walker)
        log.note = _recovery_note(log, failure)
        warnings.warn(RecoveredLogWarning(log.note), stacklevel=3)
    return log


def _take(state: _State, record) -> None:
    if isinstance(record, RawMessage):
        topic = state.by_channel.get(record.channel_id)
        if topic is not None:
            topic.decode(record.data, state.path)
    elif isinstance(record, Schema):
        state.schemas[record.id] = record
    elif isinstance(record, Channel):
        _register(state, record)
    elif isinstance(record, Metadata):
        state.metadata[record.name] = dict(record.metadata)
    elif isinstance(record, Attachment):
        state.attachments[record.name] = record.data


def _register(state: _State, record: Channel) -> None:
    if record.id in state.by_channel or record.id in state.other:
        return  # a repeat (a channel may be written again inside a chunk)
    schema = state.schemas.get(record.schema_id)
    where = f"{state.path} {record.topic}"
    if schema is not None and record.message_encoding == LEGACY_ENCODING:
        layout, columns = None, parse_legacy_schema(schema.data, where=where)
    elif schema is not None and record.message_encoding == "protobuf" \
            and COLUMNS_KEY in record.metadata:
        layout = layout_from(schema.name, schema.data, record.metadata[COLUMNS_KEY], where=where)
        columns = layout.columns
    else:
        state.other[record.id] = record.topic
        return
    if state.wanted is not None and record.topic not in state.wanted:
        state.other[record.id] = record.topic
        return
    row_bytes = sum(np.dtype(c.dtype).itemsize for c in columns)
    topic = state.topics.setdefault(record.topic, Topic(
        record.topic, columns, layout, rows_hint=min(state.size * 5 // 4 // row_bytes, 1 << 26)))
    if topic.columns != columns or topic.layout != layout:
        raise LogFormatError(f"{state.path}: topic {record.topic} changes its columns")
    state.by_channel[record.id] = topic


def _session(path: Path, metadata: dict[str, dict[str, str]]) -> dict[str, Any]:
    record = metadata.get(SESSION_RECORD)
    if record is None:
        return {}
    try:
        session = json.loads(record["session"])
    except (KeyError, ValueError, RecursionError) as exc:
        raise LogFormatError(f"{path}: the {SESSION_RECORD} metadata is not JSON "
                             f"({type(exc).__name__})") from None
    if not isinstance(session, dict):
        raise LogFormatError(f"{path}: the {SESSION_RECORD} metadata is not a JSON object")
    return session


def _end(metadata: dict[str, dict[str, str]]) -> dict[str, Any] | None:
    record = metadata.get(END_RECORD)
    if record is None:
        return None
    try:
        end = json.loads(record.get("summary", "{}"))
    except (ValueError, RecursionError):
        end = {}
    end = end if isinstance(end, dict) else {}
    end.setdefault("status", record.get("status", "unknown"))
    return end


def _loss(log: SessionLog, walker: RecordWalker) -> dict[str, Any]:
    """What a cut file lost: its unreadable tail, and — when the session says how long it was
    planned to run (``phases_ns``, ``period_ns`` or ``rate_hz``) — the samples after the last
    one recovered."""
    loss: dict[str, Any] = {"file_bytes": walker.size,
                            "unread_bytes": walker.size - walker.good_bytes,
                            "end_record": log.end is not None}
    start_ns, end_ns, period_ns = _planned(log.session)
    if end_ns is not None and period_ns:
        topic = log.topics.get(SAMPLE_TOPIC)
        last = topic.last_t_ns if topic else None
        missing = (end_ns - last) / period_ns if last is not None else \
            (end_ns - start_ns) / period_ns + 1
        loss.update(planned_end_s=end_ns * 1e-9, samples_missing=max(0, round(missing)))
    return loss


def _planned(session: dict[str, Any]) -> tuple[int | None, int | None, float | None]:
    """The first and last ``t_ns`` a session planned, and its sample period (ns), if it
    says (``phases_ns``, and ``period_ns`` or ``rate_hz``)."""
    try:
        spans = [(int(s[0]), int(s[1])) for s in session.get("phases_ns", {}).values()
                 if isinstance(s, list) and len(s) == 2]
        period = float(session.get("period_ns") or 1e9 / float(session["rate_hz"]))
        if not spans or not (math.isfinite(period) and period > 0):
            return None, None, None
        return min(s[0] for s in spans), max(s[1] for s in spans), period
    except (KeyError, TypeError, ValueError, ZeroDivisionError, AttributeError, OverflowError):
        return None, None, None


def _recovery_note(log: SessionLog, failure: Exception | None) -> str:
    kept = []
    for t in log.topics.values():
        if t.samples:
            last = t.last_t_ns * 1e-9
            kept.append(f"{t.samples} samples of {t.name} up to t = {last:.3f} s")
    what = "; ".join(kept) or "no samples"
    loss = log.loss or {}
    lost = f"; the last {loss['unread_bytes']} bytes are an incomplete chunk or record" \
        if loss.get("unread_bytes") else ""
    if "samples_missing" in loss:
        lost += f"; {loss['samples_missing']} samples of the session planned to t = " \
                f"{loss['planned_end_s']:.3f} s are missing"
    if loss.get("end_record"):
        lost += f"; its session_end ({log.end.get('status')}) was written, only the index is cut"
    reason = f" ({failure})" if failure else ""
    return (f"{log.path} was not finished (the writer was killed, or the file was cut); "
            f"recovered {what} from its complete chunks{lost}{reason}")


def log_columns(path: str | os.PathLike, topic: str = SAMPLE_TOPIC) -> tuple[Column, ...]:
    """The columns of ``topic`` without reading the samples (schemas come first in a log)."""
    path = Path(path)
    state = _State(path, {topic})
    try:
        with open(path, "rb") as stream:
            for record in RecordWalker(stream):
                if isinstance(record, (Schema, Channel)):
                    _take(state, record)
                    if topic in state.topics:
                        return state.topics[topic].columns
                elif isinstance(record, RawMessage):
                    break  # channels precede their messages
    except FileNotFoundError:
        raise LogFormatError(f"{path}: no such file") from None
    except McapError as exc:
        raise LogFormatError(f"{path}: not an MCAP session log ({exc})") from exc
    raise LogFormatError(f"{path}: no {topic} block topic; is it a workbench session log?")
