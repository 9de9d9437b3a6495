"""An MCAP writer for session logs: what a truncated file needs first, chunks the caller bounds,
messages added in bulk.

mcap's own ``Writer`` puts schemas and channels inside the first chunk (a file cut inside it
decodes nothing), writes metadata ahead of the chunk in progress (so ``session_end`` preceded
the last samples), and spends ~10 µs of Python per message. This one writes the same format
(https://mcap.dev/spec, checked by mcap's reader and mcap-protobuf-support in the tests) with:

- schemas and channels as top-level records right after the header, before any chunk;
- chunks closed by `ContainerWriter.close_chunk` only (the session writer bounds them in
  samples, bytes and wall-clock time), each followed by its message indexes;
- `ContainerWriter.add_records` taking many pre-built Message records at once (the preview);
- a complete summary section (schemas, channels, statistics, chunk, attachment and metadata
  indexes, summary offsets) and footer, so indexed readers (Foxglove, Rerun) seek.
"""

from __future__ import annotations

import struct
import zlib
from typing import BinaryIO

import numpy as np
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (Attachment, AttachmentIndex, Channel, ChunkIndex, DataEnd, Footer,
                          Header, McapRecord, Metadata, MetadataIndex, Schema, Statistics,
                          SummaryOffset)

MAGIC = b"\x89MCAP0\r\n"
MESSAGE_HEAD = struct.Struct("<BQHIQQ")  # opcode, length, channel, sequence, log, publish time
ZSTD_LEVEL = -1  # sampled doubles barely compress (level 1: 0.79 of the size, -1: 0.85) and
# -1 compresses 2x and decompresses 2.6x faster than 1 (64 KB chunks, this VM)


def _bytes(record: McapRecord) -> bytes:
    builder = RecordBuilder()
    record.write(builder)
    return builder.end()


class ContainerWriter:
    """Write an MCAP file to ``stream`` (binary, append-only: nothing is ever rewritten).

    ``profile`` and ``library`` go into the MCAP header; ``compression`` is ``"zstd"``,
    ``"lz4"`` or ``""``. Messages accumulate in the open
    chunk until `close_chunk`; `finish` closes it and writes the summary and footer.
    """

    def __init__(self, stream: BinaryIO, *, profile: str, library: str,
                 compression: str = "zstd"):
        if compression not in ("zstd", "lz4", ""):
            raise ValueError(f"unsupported chunk compression {compression!r}")
        self._out = stream
        self._pos = 0
        self._compression = compression
        self._compress = _compressor(compression)
        self._schemas: list[Schema] = []
        self._channels: list[Channel] = []
        self._chunk_indexes: list[ChunkIndex] = []
        self._attachment_indexes: list[AttachmentIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._counts: dict[int, int] = {}
        self._time_range: list[int] = []
        self._reset_chunk()
        self._write(MAGIC)
        self._write(_bytes(Header(profile=profile, library=library)))

    # records outside chunks -------------------------------------------------------------
    def add_schema(self, name: str, encoding: str, data: bytes) -> int:
        """Write a Schema record; returns its id."""
        schema = Schema(id=len(self._schemas) + 1, name=name, encoding=encoding, data=data)
        self._schemas.append(schema)
        self._write(_bytes(schema))
        return schema.id

    def add_channel(self, topic: str, encoding: str, schema_id: int,
                    metadata: dict[str, str] | None = None) -> int:
        """Write a Channel record on ``schema_id``; returns its id."""
        channel = Channel(id=len(self._channels) + 1, topic=topic, message_encoding=encoding,
                          schema_id=schema_id, metadata=dict(metadata or {}))
        self._channels.append(channel)
        self._counts[channel.id] = 0
        self._write(_bytes(channel))
        return channel.id

    def add_metadata(self, name: str, values: dict[str, str]) -> None:
        """Write a Metadata record now (after the chunks already closed) and index it."""
        data = _bytes(Metadata(name=name, metadata=values))
        self._metadata_indexes.append(MetadataIndex(offset=self._pos, length=len(data),
                                                    name=name))
        self._write(data)

    def add_attachment(self, *, name: str, media_type: str, data: bytes, log_time: int,
                       create_time: int) -> None:
        """Write an Attachment record and index it (``log_time``, ``create_time`` in ns)."""
        record = _bytes(Attachment(create_time=create_time, log_time=log_time, name=name,
                                   media_type=media_type, data=data))
        self._attachment_indexes.append(AttachmentIndex(
            offset=self._pos, length=len(record), create_time=create_time, log_time=log_time,
            data_size=len(data), name=name, media_type=media_type))
        self._write(record)

    # messages, into the open chunk ------------------------------------------------------
    def add_message(self, channel_id: int, log_time: int, data: bytes | memoryview) -> None:
        """One message; ``publish_time`` = ``log_time`` (both session time, ns)."""
        head = MESSAGE_HEAD.pack(Opcode.MESSAGE, 22 + len(data), channel_id, 0, log_time,
                                 log_time)
        self._chunk_singles.setdefault(channel_id, []).extend((log_time, self._chunk_bytes))
        self._counts[channel_id] += 1
        self._span(log_time, log_time)
        self._chunk_parts += (head, data)
        self._chunk_bytes += len(head) + len(data)

    def add_records(self, channel_id: int, log_times: np.ndarray, records: bytes,
                    offsets: np.ndarray) -> None:
        """Many Message records built by the caller: ``records`` is their concatenation,
        ``offsets`` (n,) where each starts in it, ``log_times`` (n,) their log times (ns)."""
        if not len(log_times):
            return
        times = np.asarray(log_times, dtype=np.uint64)
        self._chunk_bulk.setdefault(channel_id, []).append(
            (times, np.asarray(offsets, dtype=np.uint64) + np.uint64(self._chunk_bytes)))
        self._counts[channel_id] += len(times)
        self._span(int(times.min()), int(times.max()))
        self._chunk_parts.append(records)
        self._chunk_bytes += len(records)

    @property
    def position(self) -> int:
        """Bytes written to the stream so far."""
        return self._pos

    @property
    def chunk_bytes(self) -> int:
        """Uncompressed bytes in the open chunk."""
        return self._chunk_bytes

    def close_chunk(self) -> None:
        """Compress the open chunk and write it, then its message indexes (no-op if empty)."""
        if not (self._chunk_singles or self._chunk_bulk):
            return
        data = b"".join(self._chunk_parts)
        packed = self._compress(data)
        # a zstd frame carries its own checksum of the content (XXH64, computed while
        # compressing and checked by every zstd decoder), so the chunk's CRC-32 — a second
        # pass over the data, 7 % of the write — is left 0, which MCAP defines as "not computed"
        crc = 0 if self._compression == "zstd" else zlib.crc32(data)
        start, end = self._chunk_times
        name = self._compression.encode()
        head = struct.pack(f"<BQQQQII{len(name)}sQ", Opcode.CHUNK,
                           8 * 3 + 4 + 4 + len(name) + 8 + len(packed), start, end, len(data),
                           crc, len(name), name, len(packed))
        chunk_offset = self._pos
        self._write(head)
        self._write(packed)
        chunk_length = self._pos - chunk_offset
        index_offsets, index_start = {}, self._pos
        for channel_id in sorted({*self._chunk_singles, *self._chunk_bulk}):
            pieces = list(self._chunk_bulk.get(channel_id, []))
            if channel_id in self._chunk_singles:
                pairs = np.array(self._chunk_singles[channel_id], dtype=np.uint64).reshape(-1, 2)
                pieces.append((pairs[:, 0], pairs[:, 1]))
            index_offsets[channel_id] = self._pos
            self._write(_message_index(channel_id, pieces))
        self._chunk_indexes.append(ChunkIndex(
            message_start_time=start, message_end_time=end, chunk_start_offset=chunk_offset,
            chunk_length=chunk_length, message_index_offsets=index_offsets,
            message_index_length=self._pos - index_start, compression=self._compression,
            compressed_size=len(packed), uncompressed_size=len(data)))
        self._reset_chunk()

    def finish(self) -> None:
        """Close the open chunk, write the summary section and footer. Does not close the
        stream."""
        self.close_chunk()
        self._write(_bytes(DataEnd(data_section_crc=0)))
        summary_start = self._pos
        groups: list[tuple[int, list[McapRecord]]] = [
            (Opcode.SCHEMA, self._schemas), (Opcode.CHANNEL, self._channels),
            (Opcode.STATISTICS, [self._statistics()]), (Opcode.CHUNK_INDEX, self._chunk_indexes),
            (Opcode.ATTACHMENT_INDEX, self._attachment_indexes),
            (Opcode.METADATA_INDEX, self._metadata_indexes)]
        parts, offsets, at = [], [], summary_start
        for opcode, records in groups:
            group = b"".join(_bytes(r) for r in records)
            if group:
                offsets.append(SummaryOffset(group_opcode=opcode, group_start=at,
                                             group_length=len(group)))
                parts.append(group)
                at += len(group)
        offset_start = at
        parts += [_bytes(o) for o in offsets]
        summary = b"".join(parts)
        footer_head = struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start, offset_start)
        crc = zlib.crc32(footer_head, zlib.crc32(summary))
        self._write(summary)
        self._write(_bytes(Footer(summary_start=summary_start, summary_offset_start=offset_start,
                                  summary_crc=crc)))
        self._write(MAGIC)

    # internals ---------------------------------------------------------------------------
    def _write(self, data: bytes | memoryview) -> None:
        self._out.write(data)
        self._pos += len(data)

    def _reset_chunk(self) -> None:
        self._chunk_parts: list[bytes | memoryview] = []
        self._chunk_bytes = 0
        self._chunk_singles: dict[int, list[int]] = {}  # flat (log_time, offset) pairs
        self._chunk_bulk: dict[int, list[tuple[np.ndarray, np.ndarray]]] = {}
        self._chunk_times: list[int] = []

    def _span(self, lo: int, hi: int) -> None:
        for span in (self._chunk_times, self._time_range):
            if span:
                span[0], span[1] = min(span[0], lo), max(span[1], hi)
            else:
                span += [lo, hi]

    def _statistics(self) -> Statistics:
        start, end = self._time_range or [0, 0]
        return Statistics(
            message_count=sum(self._counts.values()), schema_count=len(self._schemas),
            channel_count=len(self._channels), attachment_count=len(self._attachment_indexes),
            metadata_count=len(self._metadata_indexes), chunk_count=len(self._chunk_indexes),
            message_start_time=start, message_end_time=end,
            channel_message_counts=dict(self._counts))


def _message_index(channel_id: int, pieces: list[tuple[np.ndarray, np.ndarray]]) -> bytes:
    """A MessageIndex record: (log_time, offset) pairs sorted by log time, as readers expect."""
    times = np.concatenate([p[0] for p in pieces])
    offsets = np.concatenate([p[1] for p in pieces])
    order = np.argsort(times, kind="stable")
    pairs = np.empty((times.size, 2), dtype="<u8")
    pairs[:, 0], pairs[:, 1] = times[order], offsets[order]
    body = pairs.tobytes()
    return struct.pack("<BQHI", Opcode.MESSAGE_INDEX, 6 + len(body), channel_id,
                       len(body)) + body


def _compressor(name: str):
    if name == "zstd":
        import zstandard

        return zstandard.ZstdCompressor(level=ZSTD_LEVEL, write_checksum=True).compress
    if name == "lz4":
        import lz4.frame

        return lz4.frame.compress
    return bytes
