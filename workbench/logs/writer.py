"""`SessionWriter`: an MCAP session log that is always finished.

Whatever ends a session — completion, an exception, Ctrl-C (the CLI maps SIGTERM to it too) —
the context manager writes a ``workbench.session_end`` record with the status and finishes the
file (summary, footer). Only ``kill -9`` or power loss leaves a file without a footer; its
complete chunks are still read back by `workbench.logs.read_log` (chunks are flushed to the OS
as they complete, and at least every ``flush_every_s`` of wall-clock time).
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from mcap.writer import CompressionType, Writer

from workbench.errors import LogFormatError, OutputExistsError, OutputPathError
import workbench.logs.preview as preview
from workbench.logs.format import (BLOCK_ENCODING, BLOCK_SCHEMA, END_RECORD, PROFILE,
                                   SESSION_FORMAT, SESSION_RECORD, Column, encode_block,
                                   schema_json)
from workbench.signals import PREVIEW_TOPIC, SAMPLE_TOPIC, T_NS, Channel

CHUNK_BYTES = 1 << 20


def prepare_output(path: str | os.PathLike, *, force: bool) -> Path:
    """Check an output path before any work starts: refuse to overwrite, create parents."""
    out = Path(path)
    if out.is_dir():
        raise OutputPathError(f"{out} is a directory; give a file name such as {out / 'run.mcap'}")
    if out.exists() and not force:
        raise OutputExistsError(f"{out} exists; choose another --out or pass --force to replace it")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputPathError(f"cannot create the directory {out.parent}: {exc.strerror}") from exc
    if not os.access(out.parent, os.W_OK):
        raise OutputPathError(f"cannot write into {out.parent}: permission denied; choose another "
                              "--out")
    return out


class SessionWriter:
    """Write one session: ``streams`` maps a topic to its channels (first must be ``t_ns``).

    ``SessionWriter(path, session={...}, streams={"/samples": channels})``; then
    ``write(topic, block)`` any number of times; ``close(status, **summary)`` or leave the
    ``with`` block. ``preview_hz`` (0 for none) adds the ``/preview`` copy of ``/samples``.
    """

    def __init__(self, path: str | os.PathLike, *, session: Mapping[str, Any],
                 streams: Mapping[str, tuple[Channel, ...]], force: bool = False,
                 preview_hz: float = 100.0, flush_every_s: float = 1.0,
                 compression: CompressionType = CompressionType.ZSTD):
        self.path = prepare_output(path, force=force)
        try:
            self._file = open(self.path, "wb")
        except OSError as exc:
            raise OutputPathError(f"cannot open {self.path} for writing: {exc.strerror}") from exc
        self._writer = Writer(self._file, chunk_size=CHUNK_BYTES, compression=compression)
        self._writer.start(profile=PROFILE, library=f"workbench {session.get('software', {}).get('workbench', '')}".strip())
        self._writer.add_metadata(SESSION_RECORD, {"format": SESSION_FORMAT,
                                                   "session": json.dumps(session, default=_json)})
        self._columns: dict[str, tuple[Column, ...]] = {}
        self._channel_ids: dict[str, int] = {}
        for topic, channels in streams.items():
            self._add_stream(topic, channels)
        self.samples = {topic: 0 for topic in streams}
        self._preview_period = round(1e9 / preview_hz) if preview_hz > 0 else 0
        self._preview_bucket = -1
        if self._preview_period and SAMPLE_TOPIC in streams:
            fields = [c.name for c in self._columns[SAMPLE_TOPIC][1:]]
            sid = self._writer.register_schema(preview.SCHEMA_NAME, "protobuf",
                                               preview.descriptor_set(fields))
            self._preview_id = self._writer.register_channel(PREVIEW_TOPIC, "protobuf", sid)
        else:
            self._preview_period = 0
        self._flush_every = flush_every_s
        self._last_flush = time.monotonic()
        self._closed = False

    def _add_stream(self, topic: str, channels: tuple[Channel, ...]) -> None:
        if not channels or channels[0] != T_NS:
            raise LogFormatError(f"stream {topic}: the first channel must be t_ns")
        columns = tuple(Column.of(c) for c in channels)
        sid = self._writer.register_schema(BLOCK_SCHEMA, BLOCK_ENCODING, schema_json(columns))
        self._channel_ids[topic] = self._writer.register_channel(topic, BLOCK_ENCODING, sid)
        self._columns[topic] = columns

    def write(self, topic: str, block: Mapping[str, np.ndarray]) -> None:
        """Append a block of samples (columns by channel name) to ``topic``."""
        t = np.asarray(block[T_NS.name], dtype=np.int64)
        if t.size == 0:
            return
        data = encode_block(self._columns[topic], block)
        t0 = int(t[0])
        self._writer.add_message(self._channel_ids[topic], log_time=t0, publish_time=t0, data=data)
        self.samples[topic] += t.size
        if topic == SAMPLE_TOPIC and self._preview_period:
            self._write_preview(t, block)
        if self._flush_every and time.monotonic() - self._last_flush > self._flush_every:
            self.flush()

    def _write_preview(self, t: np.ndarray, block: Mapping[str, np.ndarray]) -> None:
        idx, self._preview_bucket = preview.pick(t, self._preview_period, self._preview_bucket)
        names = [c.name for c in self._columns[SAMPLE_TOPIC][1:]]
        rows = np.column_stack([np.asarray(block[n], dtype=np.float64)[idx] for n in names])
        for i, row in zip(idx.tolist(), rows.tolist()):
            ti = int(t[i])
            self._writer.add_message(self._preview_id, log_time=ti, publish_time=ti,
                                     data=preview.encode(ti, row))

    def attach(self, name: str, data: bytes, media_type: str = "application/octet-stream") -> None:
        now = time.time_ns()
        self._writer.add_attachment(create_time=now, log_time=now, name=name,
                                    media_type=media_type, data=data)

    def flush(self) -> None:
        """Close the chunk in progress and hand everything to the OS (survives kill -9)."""
        self._writer.flush()
        self._last_flush = time.monotonic()

    def close(self, status: str = "completed", **summary: Any) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            end = {"status": status, "samples": dict(self.samples), **summary}
            self._writer.add_metadata(END_RECORD, {"status": status,
                                                   "summary": json.dumps(end, default=_json)})
            self._writer.finish()
        finally:
            self._file.close()

    def __enter__(self) -> SessionWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close("completed")
        elif issubclass(exc_type, KeyboardInterrupt):
            self.close("interrupted")
        else:
            self.close("failed", error=f"{exc_type.__name__}: {exc}")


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
