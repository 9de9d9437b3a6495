"""Walk an MCAP file's records in order, chunks included, without its summary — and without
trusting a byte of it.

A log can be cut anywhere (``kill -9``, a full disk, a half copy) or be hostile. Every length
is checked against what is left before anything is read or allocated, a chunk is decompressed
only up to the size it declares and CRC-checked, and every failure is a `TruncatedLog` (the file
ends inside a record, or has no footer) or a `CorruptLog` (a record that does not parse) naming
the byte offset. `RecordWalker.good_bytes` is where the last complete record ends.

Messages become `RawMessage` (a zero-copy view of their bytes); schemas, channels, metadata and
attachments go through mcap's own record parsers; summary records are skipped (they repeat the
data section).
"""

from __future__ import annotations

import io
import os
import struct
import zlib
from collections.abc import Iterator
from typing import NamedTuple

from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Attachment, Channel, Footer, Metadata, Schema

from workbench.logs.container import MAGIC

MAX_CHUNK_BYTES = 1 << 30  # refuse to inflate a chunk past this (a hostile size field)
_HEAD = struct.Struct("<BQ")
_MESSAGE = struct.Struct("<HIQQ")
_CHANNEL_ID = struct.Struct("<H")
_CHUNK = struct.Struct("<QQQI")
_PARSERS = {Opcode.SCHEMA: Schema.read, Opcode.CHANNEL: Channel.read,
            Opcode.METADATA: Metadata.read, Opcode.ATTACHMENT: Attachment.read,
            Opcode.FOOTER: Footer.read}


class RawMessage(NamedTuple):
    """One MCAP Message record, undecoded: its channel, log time (ns since the plant's reset
    for a workbench log) and a zero-copy view of its payload."""

    channel_id: int
    log_time: int
    data: memoryview


class TruncatedLog(McapError):
    """The file ends before its footer (inside a record, or between two)."""


class CorruptLog(McapError):
    """A record that does not parse, or a chunk that fails its size or CRC check."""


class NotMcap(McapError):
    """The file does not start with the MCAP magic."""


class RecordWalker:
    """``for record in RecordWalker(stream)``: records in file order. ``complete`` is True once
    the footer and the closing magic were read; ``good_bytes`` is where the last complete
    record ends, ``size`` the file's length.

    ``keep`` (a set or dict of channel ids, which the caller may grow while walking) limits
    the messages yielded; the others are only counted in ``skipped`` (channel id -> count),
    which spares a `RawMessage` per preview message.
    """

    def __init__(self, stream, keep=None):
        self._stream = stream
        self._keep = keep
        self.skipped: dict[int, int] = {}
        self.size = _size(stream)
        self.good_bytes = 0
        self.complete = False
        self._zstd = None

    def __iter__(self) -> Iterator[object]:
        if self._stream.read(len(MAGIC)) != MAGIC:
            raise NotMcap("the file does not start with the MCAP magic bytes")
        pos = self.good_bytes = len(MAGIC)
        in_summary = False
        while True:
            head = self._stream.read(_HEAD.size)
            if len(head) < _HEAD.size:
                raise TruncatedLog(f"the file ends at byte {self.size}, before its footer")
            opcode, length = _HEAD.unpack(head)
            if length > self.size - pos - _HEAD.size:
                raise TruncatedLog(f"the record at byte {pos} ({length} bytes) runs past the end "
                                   f"of the file ({self.size} bytes)")
            body = self._stream.read(length)
            where, pos = pos, pos + _HEAD.size + length
            if opcode == Opcode.FOOTER:
                yield _parse(opcode, body, where)
                if self._stream.read(len(MAGIC)) != MAGIC:
                    raise TruncatedLog(f"the file ends at byte {self.size}, inside its "
                                       "closing magic")
                self.good_bytes, self.complete = pos + len(MAGIC), True
                return
            if opcode == Opcode.DATA_END:
                in_summary = True
            elif opcode == Opcode.CHUNK and not in_summary:
                yield from self._chunk(body, where)
            elif opcode == Opcode.MESSAGE and not in_summary:
                message = _message(body, where)
                if self._keep is None or message.channel_id in self._keep:
                    yield message
                else:
                    self._skip(message.channel_id)
            elif opcode in _PARSERS and not in_summary:
                yield _parse(opcode, body, where)
            self.good_bytes = pos

    def _skip(self, channel_id: int) -> None:
        self.skipped[channel_id] = self.skipped.get(channel_id, 0) + 1

    def _chunk(self, body: bytes, where: int) -> Iterator[object]:
        data = _inflate(body, where, self)
        view = memoryview(data)
        keep, skipped = self._keep, self.skipped
        offset, end = 0, len(data)
        while offset < end:
            if end - offset < _HEAD.size:
                raise CorruptLog(f"the chunk at byte {where} ends inside a record header")
            opcode, length = _HEAD.unpack_from(data, offset)
            body_at = offset + _HEAD.size
            if length > end - body_at:
                raise CorruptLog(f"a record in the chunk at byte {where} runs past the chunk")
            offset = body_at + length
            if opcode == Opcode.MESSAGE:
                if length < _MESSAGE.size:
                    raise CorruptLog(f"a message in the chunk at byte {where} is {length} "
                                     "bytes long")
                channel_id = _CHANNEL_ID.unpack_from(data, body_at)[0]
                if keep is None or channel_id in keep:
                    yield _message(view[body_at:offset], where)
                else:
                    skipped[channel_id] = skipped.get(channel_id, 0) + 1
            elif opcode in (Opcode.SCHEMA, Opcode.CHANNEL):
                yield _parse(opcode, data[body_at:offset], where)

    def zstd(self):
        """The walker's zstd decompressor, made on first use (zstandard is imported lazily)."""
        if self._zstd is None:
            import zstandard

            self._zstd = zstandard.ZstdDecompressor()
        return self._zstd


def _size(stream) -> int:
    try:
        return os.fstat(stream.fileno()).st_size
    except (AttributeError, OSError, io.UnsupportedOperation):
        here = stream.tell()
        end = stream.seek(0, io.SEEK_END)
        stream.seek(here)
        return end


def _parse(opcode: int, body: bytes, where: int):
    try:
        return _PARSERS[opcode](ReadDataStream(io.BytesIO(body)))
    except (McapError, struct.error, ValueError, EOFError, IndexError, KeyError) as exc:
        raise CorruptLog(f"the {Opcode(opcode).name.lower()} record at byte {where} does not "
                         f"parse ({type(exc).__name__})") from None


def _message(body, where: int) -> RawMessage:
    if len(body) < _MESSAGE.size:
        raise CorruptLog(f"the message record at byte {where} is {len(body)} bytes long")
    channel_id, _, log_time, _ = _MESSAGE.unpack_from(body, 0)
    return RawMessage(channel_id, log_time, memoryview(body)[_MESSAGE.size:])


def _inflate(body: bytes, where: int, walker: RecordWalker) -> bytes:
    """The chunk's records, decompressed and checked against its declared size and CRC."""
    try:
        _, _, size, crc = _CHUNK.unpack_from(body, 0)
        (name_len,) = struct.unpack_from("<I", body, _CHUNK.size)
        at = _CHUNK.size + 4
        compression = bytes(body[at:at + name_len]).decode()
        (data_len,) = struct.unpack_from("<Q", body, at + name_len)
    except (struct.error, UnicodeDecodeError):
        raise CorruptLog(f"the chunk header at byte {where} does not parse") from None
    start = at + name_len + 8
    packed = memoryview(body)[start:start + data_len]
    if len(packed) != data_len or size > MAX_CHUNK_BYTES:
        raise CorruptLog(f"the chunk at byte {where} declares {data_len} bytes ({size} "
                         "uncompressed), which it does not hold")
    data = _decompress(compression, packed, size, where, walker)
    if len(data) != size:
        raise CorruptLog(f"the chunk at byte {where} inflates to {len(data)} bytes, not the "
                         f"{size} it declares")
    if crc and zlib.crc32(data) != crc:
        raise CorruptLog(f"the chunk at byte {where} fails its CRC")
    return data


def _decompress(compression: str, packed: memoryview, size: int, where: int,
                walker: RecordWalker) -> bytes:
    try:
        if compression == "zstd":
            import zstandard

            declared = zstandard.frame_content_size(packed)
            if declared > size:  # -1: not declared, then max_output_size bounds it
                raise CorruptLog(f"the chunk at byte {where} inflates past its declared size")
            return walker.zstd().decompress(packed, max_output_size=size)
        if compression == "lz4":
            import lz4.frame

            return lz4.frame.LZ4FrameDecompressor().decompress(bytes(packed), max_length=size)
        if compression == "":
            return bytes(packed)
    except CorruptLog:
        raise
    except Exception as exc:  # noqa: BLE001 — the codecs raise their own types on bad input
        raise CorruptLog(f"the chunk at byte {where} does not decompress "
                         f"({type(exc).__name__}: {exc})") from None
    raise CorruptLog(f"the chunk at byte {where} uses compression {compression!r}, which the "
                     "workbench does not read (zstd, lz4 or none)")


def iter_records(stream) -> Iterator[object]:
    """Records in file order (see `RecordWalker`)."""
    return iter(RecordWalker(stream))
