"""Walk an MCAP file's records fast, chunks included, without its summary.

mcap's StreamReader parses every record inside a chunk into Python objects (~20 µs each), which
dominated reading logs with many small preview messages. Here chunks are decompressed and
CRC-checked once, and the records inside are sliced with ``struct`` (messages become a
`RawMessage` holding a zero-copy view of their bytes); only schemas and channels, which are few,
go through mcap's own parsers.
"""

from __future__ import annotations

import io
import struct
import zlib
from collections.abc import Iterator
from typing import NamedTuple

from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Message, Schema
from mcap.stream_reader import StreamReader

_HEAD = struct.Struct("<BQ")
_MESSAGE = struct.Struct("<HIQQ")


class RawMessage(NamedTuple):
    channel_id: int
    log_time: int
    data: memoryview


class CorruptChunk(McapError):
    pass


def iter_records(stream) -> Iterator[object]:
    """Records in file order: `RawMessage` for messages, mcap record objects otherwise."""
    for record in StreamReader(stream, emit_chunks=True, record_size_limit=1 << 31).records:
        if isinstance(record, Chunk):
            yield from _chunk(record)
        elif isinstance(record, Message):
            yield RawMessage(record.channel_id, record.log_time, memoryview(record.data))
        else:
            yield record


def _chunk(chunk: Chunk) -> Iterator[object]:
    data = _decompress(chunk)
    if chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc:
        raise CorruptChunk(f"chunk starting at log time {chunk.message_start_time} fails its CRC")
    view = memoryview(data)
    offset, end = 0, len(data)
    while offset < end:
        opcode, length = _HEAD.unpack_from(data, offset)
        body = offset + _HEAD.size
        offset = body + length
        if opcode == Opcode.MESSAGE:
            channel_id, _, log_time, _ = _MESSAGE.unpack_from(data, body)
            yield RawMessage(channel_id, log_time, view[body + _MESSAGE.size:offset])
        elif opcode == Opcode.SCHEMA:
            yield Schema.read(ReadDataStream(io.BytesIO(data[body:offset])))
        elif opcode == Opcode.CHANNEL:
            yield Channel.read(ReadDataStream(io.BytesIO(data[body:offset])))


def _decompress(chunk: Chunk) -> bytes:
    if chunk.compression == "zstd":
        import zstandard

        return zstandard.ZstdDecompressor().decompress(chunk.data,
                                                       max_output_size=chunk.uncompressed_size)
    if chunk.compression == "lz4":
        import lz4.frame

        return lz4.frame.decompress(chunk.data)
    if chunk.compression == "":
        return bytes(chunk.data)
    raise McapError(f"unsupported chunk compression {chunk.compression!r}")
