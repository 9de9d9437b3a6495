"""Read a session log into polars, recovering what a crash left.

The reader walks the file's records in order, so it needs neither the summary nor the footer:
a log cut short by ``kill -9`` yields every complete chunk, and `RecoveredLogWarning` says how
much was recovered and where the file ends.
"""

from __future__ import annotations

import json
import os
import struct
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl
from mcap.exceptions import McapError
from mcap.records import Attachment, Channel, Footer, Metadata, Schema

from workbench.errors import LogFormatError
from workbench.logs.records import RawMessage, iter_records
from workbench.logs.format import (BLOCK_ENCODING, END_RECORD, SESSION_RECORD, Column,
                                   decode_block, parse_schema)
from workbench.signals import SAMPLE_TOPIC


class RecoveredLogWarning(UserWarning):
    """A log without its footer was read up to its last complete chunk."""


@dataclass
class Topic:
    name: str
    columns: tuple[Column, ...]
    messages: int = 0
    parts: list[list[np.ndarray]] = field(default_factory=list, repr=False)

    @property
    def samples(self) -> int:
        return sum(len(p[0]) for p in self.parts)


@dataclass
class SessionLog:
    """A session log in memory: metadata, topics and their samples.

    ``complete`` is False when the file lacked its footer; ``note`` then says what was kept.
    """

    path: Path
    session: dict[str, Any]
    end: dict[str, Any] | None
    topics: dict[str, Topic]
    other_topics: dict[str, int]
    attachments: dict[str, bytes]
    complete: bool
    note: str | None = None

    def frame(self, topic: str = SAMPLE_TOPIC) -> pl.DataFrame:
        """All samples of ``topic`` as a DataFrame (columns as in the schema)."""
        if topic not in self.topics:
            raise LogFormatError(f"{self.path}: no block topic {topic!r}; it has "
                                 f"{', '.join(self.topics) or 'none'}")
        t = self.topics[topic]
        data = {}
        for i, c in enumerate(t.columns):
            arrays = [p[i] for p in t.parts]
            data[c.name] = np.concatenate(arrays) if arrays else np.empty(0, dtype=c.dtype)
        return pl.DataFrame(data)

    def units(self, topic: str = SAMPLE_TOPIC) -> dict[str, str]:
        return {c.name: c.unit for c in self.topics[topic].columns}


def read_log(path: str | os.PathLike, *, topics: set[str] | None = None) -> SessionLog:
    """Read ``path``; ``topics`` limits which block topics are decoded (default: all)."""
    path = Path(path)
    try:
        stream = open(path, "rb")
    except FileNotFoundError:
        raise LogFormatError(f"{path}: no such file") from None
    except OSError as exc:
        raise LogFormatError(f"{path}: cannot open ({exc.strerror})") from exc
    with stream:
        return _read(path, stream, topics)


def _read(path: Path, stream, wanted: set[str] | None) -> SessionLog:
    schemas: dict[int, Schema] = {}
    by_channel: dict[int, Topic] = {}
    other: dict[int, str] = {}
    other_counts: dict[str, int] = {}
    topics: dict[str, Topic] = {}
    metadata: dict[str, dict[str, str]] = {}
    attachments: dict[str, bytes] = {}
    complete, failure, records = False, None, 0
    try:
        for record in iter_records(stream):
            records += 1
            if isinstance(record, RawMessage):
                topic = by_channel.get(record.channel_id)
                if topic is not None:
                    topic.parts.append(decode_block(topic.columns, record.data, where=str(path)))
                    topic.messages += 1
                elif record.channel_id in other:
                    name = other[record.channel_id]
                    other_counts[name] = other_counts.get(name, 0) + 1
            elif isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                _register(path, record, schemas, wanted, by_channel, other, topics)
            elif isinstance(record, Metadata):
                metadata[record.name] = dict(record.metadata)
            elif isinstance(record, Attachment):
                attachments[record.name] = record.data
            elif isinstance(record, Footer):
                complete = True
    except (McapError, EOFError, struct.error, ValueError, OSError) as exc:
        if records == 0:
            raise LogFormatError(f"{path}: not an MCAP session log ({exc})") from exc
        failure = exc
    session = _session(path, metadata)
    end = json.loads(metadata[END_RECORD]["summary"]) if END_RECORD in metadata else None
    log = SessionLog(path, session, end, topics, other_counts, attachments, complete)
    if not complete:
        log.note = _recovery_note(log, failure)
        warnings.warn(RecoveredLogWarning(log.note), stacklevel=3)
    return log


def _register(path, record, schemas, wanted, by_channel, other, topics) -> None:
    schema = schemas.get(record.schema_id)
    if record.message_encoding == BLOCK_ENCODING and schema is not None:
        if wanted is not None and record.topic not in wanted:
            return
        columns = parse_schema(schema.data, where=f"{path} {record.topic}")
        topic = topics.setdefault(record.topic, Topic(record.topic, columns))
        if topic.columns != columns:
            raise LogFormatError(f"{path}: topic {record.topic} changes its columns")
        by_channel[record.id] = topic
    else:
        other[record.id] = record.topic


def _session(path: Path, metadata: dict[str, dict[str, str]]) -> dict[str, Any]:
    record = metadata.get(SESSION_RECORD)
    if record is None:
        return {}
    try:
        return json.loads(record["session"])
    except (KeyError, ValueError) as exc:
        raise LogFormatError(f"{path}: the {SESSION_RECORD} metadata is not JSON ({exc})") from exc


def _recovery_note(log: SessionLog, failure: Exception | None) -> str:
    kept = []
    for t in log.topics.values():
        n = t.samples
        if n and t.parts:
            last = t.parts[-1][0][-1] * 1e-9
            kept.append(f"{n} samples of {t.name} up to t = {last:.3f} s")
    what = "; ".join(kept) or "no samples"
    reason = f" ({type(failure).__name__})" if failure else ""
    return (f"{log.path} was not finished (the writer was killed?); recovered {what} from its "
            f"complete chunks{reason}")


def log_columns(path: str | os.PathLike, topic: str = SAMPLE_TOPIC) -> tuple[Column, ...]:
    """The columns of ``topic`` without reading the samples (schemas come first in a log)."""
    path = Path(path)
    schemas: dict[int, Schema] = {}
    try:
        with open(path, "rb") as stream:
            for record in iter_records(stream):
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel) and record.topic == topic:
                    if record.message_encoding != BLOCK_ENCODING or record.schema_id not in schemas:
                        break
                    return parse_schema(schemas[record.schema_id].data, where=f"{path} {topic}")
    except FileNotFoundError:
        raise LogFormatError(f"{path}: no such file") from None
    except (McapError, EOFError, struct.error, ValueError) as exc:
        raise LogFormatError(f"{path}: not an MCAP session log ({exc})") from exc
    raise LogFormatError(f"{path}: no {topic} block topic; is it a workbench session log?")
