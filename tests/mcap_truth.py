"""What a session log holds as mcap's record parsers and protobuf see it — no workbench code —
for tests that check the workbench's reader against it."""

import io
import struct

import zstandard
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Schema
from mcap_protobuf.decoder import DecoderFactory


def chunks_of(data: bytes, topic: str = "/samples") -> list[tuple[int, int]]:
    """(end offset, number of ``topic`` samples) of each complete chunk of ``data``, walking
    the top-level records (no summary needed: ``data`` may be cut anywhere)."""
    pos, out, schemas, decode, channel_id = 8, [], {}, None, None
    while pos + 9 <= len(data):
        opcode, length = struct.unpack_from("<BQ", data, pos)
        end = pos + 9 + length
        if end > len(data):
            break
        stream = ReadDataStream(io.BytesIO(data[pos + 9:end]))
        if opcode == Opcode.SCHEMA:
            schema = Schema.read(stream)
            schemas[schema.id] = schema
        elif opcode == Opcode.CHANNEL:
            channel = Channel.read(stream)
            if channel.topic == topic:
                channel_id = channel.id
                decode = DecoderFactory().decoder_for("protobuf", schemas[channel.schema_id])
        elif opcode == Opcode.CHUNK:
            chunk = Chunk.read(stream)
            records = zstandard.ZstdDecompressor().decompress(
                chunk.data, max_output_size=chunk.uncompressed_size)
            out.append((end, _count(records, channel_id, decode)))
        pos = end
    return out


def _count(records: bytes, channel_id: int, decode) -> int:
    n, pos = 0, 0
    while pos < len(records):
        opcode, length = struct.unpack_from("<BQ", records, pos)
        body = records[pos + 9:pos + 9 + length]
        if opcode == Opcode.MESSAGE and struct.unpack_from("<H", body)[0] == channel_id:
            n += len(decode(body[22:]).t_ns)
        pos += 9 + length
    return n
