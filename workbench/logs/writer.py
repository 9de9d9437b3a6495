"""`SessionWriter`: an MCAP session log that is always finished, bounded in what a crash can
lose, and in place only when the session succeeded.

- Whatever ends a session — completion, an exception, Ctrl-C (the CLI maps SIGTERM to it) — the
  context manager closes the last chunk, writes ``workbench.session_end`` after it and finishes
  the file (summary, footer).
- The file is ``NAME.partial.mcap`` while it is written (`workbench.logs.output`). A session that
  ends ``completed`` — or ``diverged``: the divergence detector stopped a trial, which is a
  result, recorded whole and legitimately — is moved onto ``NAME.mcap``. One that ends
  ``interrupted`` or ``failed`` stays ``NAME.partial.mcap``, finished and readable, and a
  `PartialLogWarning` says where; an existing ``NAME.mcap`` is left as it was.
- A chunk holds at most `CHUNK_SAMPLES` samples and `CHUNK_BYTES` bytes (a block is split
  across messages if need be), and is closed at least every ``flush_every_s`` of wall-clock
  time; each closed chunk is handed to the OS at once. ``kill -9`` therefore loses at most one
  chunk, whatever the pace — a simulator logs far faster than real time — and
  `workbench.logs.read_log` reads every complete chunk of what it leaves.
"""

from __future__ import annotations

import json
import os
import time
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

import workbench.logs.preview as preview
from workbench.errors import LogFormatError
from workbench.logs.blocks import BlockLayout, descriptor_set, encode_block
from workbench.logs.container import MESSAGE_HEAD, ContainerWriter
from workbench.logs.format import (BLOCK_ENCODING, BLOCK_SCHEMA, END_RECORD, PROFILE,
                                   SESSION_FORMAT, SESSION_RECORD, columns_for,
                                   columns_metadata)
from workbench.logs.output import (EarlyWriteback, open_new, partial_path, prepare_output,
                                   publish)
from workbench.signals import PREVIEW_TOPIC, SAMPLE_TOPIC, T_NS, Channel

CHUNK_SAMPLES = 2048  # a kill -9 loses at most this many samples (0.2 s at 10 kHz)
CHUNK_BYTES = 512 * 1024  # ... and at most this much data, however wide the rows
PREVIEW_BATCH = 16_384  # samples averaged into preview messages at once (numpy's per-call cost)
SUCCESS = ("completed", "diverged")  # the statuses whose log is moved onto its target


class PartialLogWarning(UserWarning):
    """A session ended interrupted or failed; its finished log kept its ``.partial`` name."""


class SessionWriter:
    """Write one session: ``streams`` maps a topic to its channels (first must be ``t_ns``).

    ``SessionWriter(path, session={...}, streams={"/samples": channels})``; then
    ``write(topic, block)`` any number of times; ``close(status, **summary)`` or leave the
    ``with`` block. ``preview_hz`` (0 for none) adds the ``/preview`` copy of ``/samples``.
    ``path`` is the target; ``written`` is where the file is (its ``.partial`` name until a
    successful close moves it).

    Parameters
    ----------
    path : str or os.PathLike
        The target log (``runs/x.mcap``); refused if it exists, unless ``force``.
    session : mapping
        The session record (plant, parameters, excitation, rates, seed, …), stored as JSON.
    streams : mapping of str to tuple of Channel
        Each block topic's channels, ``t_ns`` first.
    force : bool
        Replace an existing target (only once the session succeeds).
    preview_hz : float
        Rate of the ``/preview`` window means, Hz; 0 for no preview.
    flush_every_s : float
        Longest wall-clock time between two closed chunks, s (0: bound by size only).
    compression : str
        Chunk compression: ``"zstd"``, ``"lz4"`` or ``""``.
    """

    def __init__(self, path: str | os.PathLike, *, session: Mapping[str, Any],
                 streams: Mapping[str, tuple[Channel, ...]], force: bool = False,
                 preview_hz: float = 100.0, flush_every_s: float = 1.0,
                 compression: str = "zstd"):
        self.path = prepare_output(path, force=force)
        self.written = partial_path(self.path)
        self._force = force
        self._layouts = {topic: BlockLayout.of(_columns(topic, c)) for topic, c in streams.items()}
        self._file = open_new(self.written, force=force)
        self._writeback = EarlyWriteback(self._file)
        try:
            self._open(session, compression)
            self._open_preview(streams, preview_hz)
        except BaseException:  # nothing worth keeping was written
            self._file.close()
            self.written.unlink(missing_ok=True)
            raise
        self.samples = {topic: 0 for topic in streams}
        self._chunk_samples = 0
        self._flush_every = flush_every_s
        self._last_flush = time.monotonic()
        self._closed = False

    def _open(self, session: Mapping[str, Any], compression: str) -> None:
        version = session.get("software", {}).get("workbench", "")
        self._mcap = ContainerWriter(self._file, profile=PROFILE, compression=compression,
                                     library=f"workbench {version}".strip())
        self._mcap.add_metadata(SESSION_RECORD, {"format": SESSION_FORMAT,
                                                 "session": json.dumps(session, default=_json)})
        self._channel_ids = {}
        for topic, layout in self._layouts.items():
            sid = self._mcap.add_schema(BLOCK_SCHEMA, "protobuf", descriptor_set(layout.columns))
            self._channel_ids[topic] = self._mcap.add_channel(
                topic, BLOCK_ENCODING, sid, columns_metadata(layout.columns))
        self._file.flush()  # the session record and the channels survive any crash

    def _open_preview(self, streams, preview_hz: float) -> None:
        self._preview = None
        if not (preview_hz > 0 and SAMPLE_TOPIC in streams):
            return
        columns = self._layouts[SAMPLE_TOPIC].columns[1:]
        fields = [c.field for c in columns]
        sid = self._mcap.add_schema(preview.SCHEMA_NAME, "protobuf",
                                    preview.descriptor_set(fields))
        self._preview_id = self._mcap.add_channel(
            PREVIEW_TOPIC, "protobuf", sid,
            {preview.FIELDS_KEY: json.dumps({c.field: c.name for c in columns})})
        self._preview_names = [c.name for c in columns]
        self._preview = preview.WindowMeans(round(1e9 / preview_hz), len(columns))
        self._pending = preview.Pending(len(columns), 2 * PREVIEW_BATCH)

    def write(self, topic: str, block: Mapping[str, np.ndarray]) -> None:
        """Append a block of samples (columns by channel name, each (n,)) to ``topic``.

        Parameters
        ----------
        topic : str
            One of the ``streams`` the writer was opened with.
        block : mapping of str to ndarray
            Every channel of the topic by name, each shape (n,) in the channel's unit;
            ``t_ns`` (int64, ns since the plant's reset, ≥ 0) continues the previous block.
        """
        t = np.asarray(block[T_NS.name], dtype=np.int64)
        if t.size == 0:
            return
        if t[0] < 0:
            raise LogFormatError(f"{topic}: t_ns must be ≥ 0 (ns since the reset), got {t[0]}")
        layout = self._layouts[topic]
        step = max(1, min(CHUNK_SAMPLES, (CHUNK_BYTES - _framing(layout)) // _row_bytes(layout)))
        for start in range(0, t.size, step):
            part = block if t.size <= step else {c.name: block[c.name][start:start + step]
                                                 for c in layout.columns}
            self._write_part(topic, layout, part, t[start:start + step])
        if topic == SAMPLE_TOPIC and self._preview is not None:
            self._preview_block(t, [block[n] for n in self._preview_names])
        if self._flush_every and time.monotonic() - self._last_flush > self._flush_every:
            self.flush()

    def _write_part(self, topic, layout, part, t: np.ndarray) -> None:
        data = encode_block(layout, part)
        if self._chunk_samples + t.size > CHUNK_SAMPLES or \
                self._mcap.chunk_bytes + MESSAGE_HEAD.size + len(data) > CHUNK_BYTES:
            self._close_chunk()
        self._mcap.add_message(self._channel_ids[topic], int(t[0]), data)
        self._chunk_samples += t.size
        self.samples[topic] += t.size

    def _preview_block(self, t: np.ndarray, columns: list) -> None:
        """Queue a block for the preview; average the queue once it holds a batch (numpy's
        per-call cost is paid per batch, not per block)."""
        pending = self._pending
        if pending.count + t.size > pending.capacity:
            self._write_preview()
        if t.size > pending.capacity:
            self._add_preview(*self._preview.add(t, np.vstack(columns).astype(np.float64)))
            return
        pending.append(t, columns)
        if pending.count >= PREVIEW_BATCH:
            self._write_preview()

    def _write_preview(self, last: bool = False) -> None:
        """Preview messages for the windows completed by the samples pending (all, if last)."""
        if self._pending.count:
            self._add_preview(*self._preview.add(*self._pending.take()))
        if last:
            self._add_preview(*self._preview.flush())

    def _add_preview(self, t: np.ndarray, means: np.ndarray) -> None:
        """Preview messages into the open chunk, or the next ones: they count towards the
        byte bound like the samples."""
        size = preview.message_dtype(means.shape[0]).itemsize
        room = max(1, CHUNK_BYTES // size)
        for start in range(0, t.size, room):
            part = slice(start, start + room)
            data, offsets = preview.records(self._preview_id, t[part], means[:, part])
            if self._mcap.chunk_bytes + len(data) > CHUNK_BYTES:
                self._close_chunk()
            self._mcap.add_records(self._preview_id, t[part], data, offsets)

    def _close_chunk(self) -> None:
        self._mcap.close_chunk()
        self._file.flush()  # to the OS: what kill -9 leaves
        self._writeback.handed(self._mcap.position)
        self._chunk_samples = 0

    def attach(self, name: str, data: bytes, media_type: str = "application/octet-stream") -> None:
        """Store ``data`` as an MCAP attachment ``name`` (log and create time: now, ns)."""
        now = time.time_ns()
        self._mcap.add_attachment(name=name, media_type=media_type, data=data, log_time=now,
                                  create_time=now)

    def flush(self) -> None:
        """Close the chunk in progress and hand everything to the OS (survives kill -9)."""
        if self._preview is not None:
            self._write_preview()
        self._close_chunk()
        self._last_flush = time.monotonic()

    def close(self, status: str = "completed", **summary: Any) -> None:
        """Finish the file: the last chunk, then ``session_end`` with ``status`` and
        ``summary``, then the summary section and footer; move it onto ``path`` if the status
        is a success (`SUCCESS`), else warn where it was kept.

        Parameters
        ----------
        status : str
            ``completed``, ``diverged``, ``interrupted`` or ``failed``.
        **summary
            Further JSON-serialisable fields of the ``session_end`` record.
        """
        if self._closed:
            return
        self._closed = True
        try:
            if self._preview is not None:
                self._write_preview(last=True)
            self._close_chunk()
            end = {"status": status, "samples": dict(self.samples), **summary}
            self._mcap.add_metadata(END_RECORD, {"status": status,
                                                 "summary": json.dumps(end, default=_json)})
            self._mcap.finish()
            self._file.flush()
            os.fsync(self._file.fileno())
        finally:
            self._file.close()
        if status in SUCCESS:
            publish(self.written, self.path, force=self._force)
            self.written = self.path
        else:
            kept = "was left as it was" if self.path.exists() else "was not written"
            warnings.warn(PartialLogWarning(
                f"the session ended {status}: its log is {self.written}, finished and readable "
                f"({self.path} {kept})"), stacklevel=2)

    def __enter__(self) -> SessionWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close("completed")
        elif issubclass(exc_type, KeyboardInterrupt):
            self.close("interrupted")
        else:
            self.close("failed", error=f"{exc_type.__name__}: {exc}")


def _columns(topic: str, channels: tuple[Channel, ...]):
    if not channels or channels[0] != T_NS:
        raise LogFormatError(f"stream {topic}: the first channel must be t_ns")
    return columns_for(tuple(channels))


def _row_bytes(layout: BlockLayout) -> int:
    return sum(dt.itemsize for dt in layout.dtypes)


def _framing(layout: BlockLayout) -> int:
    """The most bytes a block message holds besides its values: the record head, and a tag
    and a (≤ 5-byte) length per field."""
    return MESSAGE_HEAD.size + sum(len(tag) + 5 for tag in layout.tags)


def _json(value: Any) -> Any:
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (np.floating,)):
        return float(value)
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")
