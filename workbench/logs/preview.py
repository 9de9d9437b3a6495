"""A low-rate protobuf copy of the samples, so Foxglove and Rerun plot a log with no plugin.

Rerun (≥ 0.25) and Foxglove decode protobuf channels from the schema's FileDescriptorSet; they do
not decode our column blocks (or JSON). Messages are encoded by hand: every field is a
``double`` except ``t_ns`` (int64 varint), which keeps this free of generated code.
"""

from __future__ import annotations

import struct

import numpy as np
from google.protobuf import descriptor_pb2

PACKAGE = "workbench"
MESSAGE = "Preview"
SCHEMA_NAME = f"{PACKAGE}.{MESSAGE}"


def descriptor_set(fields: list[str]) -> bytes:
    """Serialized FileDescriptorSet for ``message Preview { int64 t_ns = 1; double f = 2.. }``."""
    file = descriptor_pb2.FileDescriptorProto(name="workbench_preview.proto", package=PACKAGE,
                                              syntax="proto3")
    msg = file.message_type.add(name=MESSAGE)
    msg.field.add(name="t_ns", number=1, type=descriptor_pb2.FieldDescriptorProto.TYPE_INT64,
                  label=descriptor_pb2.FieldDescriptorProto.LABEL_OPTIONAL)
    for i, name in enumerate(fields):
        msg.field.add(name=name, number=i + 2,
                      type=descriptor_pb2.FieldDescriptorProto.TYPE_DOUBLE,
                      label=descriptor_pb2.FieldDescriptorProto.LABEL_OPTIONAL)
    return descriptor_pb2.FileDescriptorSet(file=[file]).SerializeToString()


def _varint(value: int) -> bytes:
    value &= (1 << 64) - 1  # two's complement for negative int64, as protobuf does
    out = bytearray()
    while True:
        byte = value & 0x7F
        value >>= 7
        if value:
            out.append(byte | 0x80)
        else:
            out.append(byte)
            return bytes(out)


def encode(t_ns: int, values: list[float]) -> bytes:
    parts = [b"\x08", _varint(int(t_ns))]
    for i, v in enumerate(values):
        parts.append(_varint(((i + 2) << 3) | 1))
        parts.append(struct.pack("<d", v))
    return b"".join(parts)


def pick(t_ns: np.ndarray, period_ns: int, last_bucket: int) -> tuple[np.ndarray, int]:
    """Indices of the first sample in each new ``period_ns`` bucket (decimation by time)."""
    buckets = t_ns // period_ns
    prev = np.concatenate([[last_bucket], buckets[:-1]])
    idx = np.flatnonzero(buckets != prev)
    return idx, int(buckets[-1]) if buckets.size else last_bucket
