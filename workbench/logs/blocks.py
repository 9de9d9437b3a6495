"""``workbench.SampleBlock``: n samples as one protobuf message, one packed field per column.

.. code-block:: proto

    syntax = "proto3";
    package workbench;
    message SampleBlock {
      repeated sfixed64 t_ns = 1;          // ns since the plant's reset
      repeated double   command = 2;       // one field per further column, in column order
      repeated double   displacement = 3;  // (float for <f4, sfixed32 for <i4)
      ...
    }

A packed fixed-width field is its tag, a varint byte length and the values' raw little-endian
bytes, so a block is written with one ``bytes`` join and read with ``np.frombuffer`` — as fast
as a custom raw layout, and decodable by every protobuf tool. The reader follows the protobuf
rules, not just this writer's output: fields in any order, a packed field split in several
runs, unpacked elements, unknown fields skipped.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from google.protobuf import descriptor_pb2
from google.protobuf.message import DecodeError

from workbench.errors import LogFormatError
from workbench.logs.format import BLOCK_SCHEMA, Column, parse_columns

_F = descriptor_pb2.FieldDescriptorProto
PROTO_TYPE = {"<i8": _F.TYPE_SFIXED64, "<f8": _F.TYPE_DOUBLE, "<f4": _F.TYPE_FLOAT,
              "<i4": _F.TYPE_SFIXED32}
PROTO_NAME = {"<i8": "sfixed64", "<f8": "double", "<f4": "float", "<i4": "sfixed32"}
_WIRE_FIXED = {8: 1, 4: 5}  # wire type of one unpacked element, by its width in bytes


def varint(value: int) -> bytes:
    """Protobuf base-128 varint of ``value`` (negative: 64-bit two's complement)."""
    value &= (1 << 64) - 1
    out = bytearray()
    while value > 0x7F:
        out.append((value & 0x7F) | 0x80)
        value >>= 7
    out.append(value)
    return bytes(out)


def read_varint(data, pos: int, end: int) -> tuple[int, int]:
    """The varint at ``data[pos]`` and the position after it; LogFormatError past ``end``."""
    value = shift = 0
    while pos < end and shift < 70:
        byte = data[pos]
        pos += 1
        value |= (byte & 0x7F) << shift
        if byte < 0x80:
            return value, pos
        shift += 7
    raise LogFormatError("a varint runs past the end of its message")


def descriptor_set(columns: tuple[Column, ...], name: str = BLOCK_SCHEMA) -> bytes:
    """The serialized FileDescriptorSet of a block message with ``columns`` (field k+1 is
    column k)."""
    package, _, message = name.rpartition(".")
    file = descriptor_pb2.FileDescriptorProto(name=f"{name.replace('.', '_')}.proto",
                                              package=package, syntax="proto3")
    msg = file.message_type.add(name=message)
    for number, c in enumerate(columns, start=1):
        msg.field.add(name=c.field, number=number, type=PROTO_TYPE[c.dtype],
                      label=_F.LABEL_REPEATED)
    return descriptor_pb2.FileDescriptorSet(file=[file]).SerializeToString()


def proto_text(columns: tuple[Column, ...]) -> str:
    """The .proto source of the block message for ``columns`` (docs, ``logs info``)."""
    lines = ['syntax = "proto3";', "package workbench;", "message SampleBlock {"]
    lines += [f"  repeated {PROTO_NAME[c.dtype]} {c.field} = {k};  // {c.name} [{c.unit}]"
              for k, c in enumerate(columns, start=1)]
    return "\n".join(lines + ["}"])


@dataclass(frozen=True)
class BlockLayout:
    """How one channel's messages map onto columns: field number -> column index."""

    columns: tuple[Column, ...]
    numbers: tuple[int, ...]
    slots: dict[int, int] = field(default_factory=dict, compare=False)
    tags: tuple[bytes, ...] = field(default=(), compare=False)
    dtypes: tuple[np.dtype, ...] = field(default=(), compare=False)

    @classmethod
    def of(cls, columns: tuple[Column, ...], numbers: tuple[int, ...] | None = None):
        """The layout of ``columns`` stored under field ``numbers`` (default 1, 2, …)."""
        numbers = numbers or tuple(range(1, len(columns) + 1))
        return cls(columns, numbers, {n: i for i, n in enumerate(numbers)},
                   tuple(varint((n << 3) | 2) for n in numbers),
                   tuple(np.dtype(c.dtype) for c in columns))


def encode_block(layout: BlockLayout, block) -> bytes:
    """A SampleBlock message from ``block`` (column name -> (n,) array).

    Parameters
    ----------
    layout : BlockLayout
        The topic's columns and field numbers.
    block : mapping of str to array_like
        Each column of ``layout`` by name, shape (n,), in its unit (``t_ns`` in ns); cast
        to the column's dtype.

    Returns
    -------
    bytes
        The serialized message (empty for n = 0).
    """
    n = len(block[layout.columns[0].name])
    parts = []
    for c, tag in zip(layout.columns, layout.tags):
        values = np.ascontiguousarray(block[c.name], dtype=c.dtype)
        if values.shape != (n,):
            raise LogFormatError(f"column {c.name!r} has shape {values.shape}, expected ({n},)")
        if n:
            parts += (tag, varint(values.nbytes), values.data)
    return b"".join(parts)


def decode_block(layout: BlockLayout, data, *, where) -> list[np.ndarray]:
    """The columns of one SampleBlock message (``data``: bytes or memoryview), each (n,).
    ``where`` (a string, or a function returning one) prefixes an error.

    Returns
    -------
    list of ndarray
        One (n,) array per column of ``layout``, in column order and the column's dtype;
        zero-copy views of ``data`` where the message is laid out as the writer lays it.
    """
    out = _canonical(layout, data)
    if out is None:
        out = _general(layout, data, where)
    n = out[0].size
    for c, values in zip(layout.columns, out):
        if values.size != n:
            raise LogFormatError(f"{_where(where)}: column {c.name!r} has {values.size} values "
                                 f"in a block of {n} samples")
    return out


def _where(where) -> str:
    return where() if callable(where) else where


def _canonical(layout: BlockLayout, data) -> list[np.ndarray] | None:
    """The fast path: every field once, in order, packed — as the writer lays it out; None
    if the message is laid out otherwise (`_general` then reads it, or says what is wrong)."""
    pos, end, out = 0, len(data), []
    try:
        for tag, dt in zip(layout.tags, layout.dtypes):
            if data[pos:pos + len(tag)] != tag:
                return None
            size, pos = read_varint(data, pos + len(tag), end)
            if size > end - pos or size % dt.itemsize:
                return None
            out.append(np.frombuffer(data, dtype=dt, count=size // dt.itemsize, offset=pos))
            pos += size
    except LogFormatError:
        return None
    return out if pos == end else None


def _general(layout: BlockLayout, data, where) -> list[np.ndarray]:
    """Any valid protobuf encoding of the message: fields in any order, packed runs split,
    unpacked elements, unknown fields skipped."""
    found: list[list[np.ndarray]] = [[] for _ in layout.columns]
    pos, end = 0, len(data)
    try:
        while pos < end:
            key, pos = read_varint(data, pos, end)
            slot, wire = layout.slots.get(key >> 3), key & 7
            if wire == 2:
                size, pos = read_varint(data, pos, end)
                if size > end - pos:
                    raise LogFormatError(f"field {key >> 3} claims {size} bytes, "
                                         f"{end - pos} are left")
                if slot is not None:
                    found[slot].append(_values(layout.columns[slot], data, pos, size))
                pos += size
            elif wire in (1, 5):
                width = 8 if wire == 1 else 4
                if width > end - pos:
                    raise LogFormatError(f"field {key >> 3} runs past the end")
                if slot is not None:
                    c = layout.columns[slot]
                    if _WIRE_FIXED[np.dtype(c.dtype).itemsize] != wire:
                        raise LogFormatError(f"field {c.field} has wire type {wire}")
                    found[slot].append(_values(c, data, pos, width))
                pos += width
            elif wire == 0 and slot is None:
                _, pos = read_varint(data, pos, end)
            else:
                raise LogFormatError(f"field {key >> 3} has wire type {wire}, which a "
                                     f"SampleBlock never holds")
    except LogFormatError as exc:
        raise LogFormatError(f"{_where(where)}: not a SampleBlock message: {exc}") from None
    return [p[0] if len(p) == 1 else np.concatenate(p) if p else np.empty(0, c.dtype)
            for p, c in zip(found, layout.columns)]


def _values(column: Column, data, pos: int, size: int) -> np.ndarray:
    dt = np.dtype(column.dtype)
    if size % dt.itemsize:
        raise LogFormatError(f"field {column.field} holds {size} bytes, not a whole number of "
                             f"{dt.itemsize}-byte values")
    return np.frombuffer(data, dtype=dt, count=size // dt.itemsize, offset=pos)


def layout_from(schema_name: str, schema_data: bytes, columns_json: str, *,
                where: str) -> BlockLayout:
    """Check a channel's columns against its schema's descriptor and map fields to columns."""
    columns = parse_columns(columns_json, where=where)
    fields = _message_fields(schema_name, schema_data, where=where)
    numbers = []
    for c in columns:
        f = fields.get(c.field)
        if f is None:
            raise LogFormatError(f"{where}: column {c.name!r} names field {c.field!r}, which "
                                 f"{schema_name} does not have")
        if f.type != PROTO_TYPE[c.dtype] or f.label != _F.LABEL_REPEATED:
            raise LogFormatError(f"{where}: field {c.field!r} must be repeated "
                                 f"{PROTO_NAME[c.dtype]} for a {c.dtype} column")
        numbers.append(f.number)
    if len(set(numbers)) != len(numbers):
        raise LogFormatError(f"{where}: two columns name the same field")
    return BlockLayout.of(columns, tuple(numbers))


def _message_fields(name: str, data: bytes, *, where: str) -> dict:
    try:
        fds = descriptor_pb2.FileDescriptorSet.FromString(bytes(data))
    except (DecodeError, ValueError) as exc:
        raise LogFormatError(f"{where}: the schema is not a FileDescriptorSet ({exc})") from None
    for file in fds.file:
        for msg in file.message_type:
            if (f"{file.package}.{msg.name}" if file.package else msg.name) == name:
                return {f.name: f for f in msg.field}
    raise LogFormatError(f"{where}: the schema does not define message {name}")
