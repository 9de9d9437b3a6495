"""The on-disk contract of a session log (docs/log-format.md is its prose form).

A session log is an MCAP file:
- ``/samples`` (and other block topics): schema ``workbench.SampleBlock``, schema and message
  encoding `BLOCK_ENCODING`; the schema data is JSON listing the columns; a message holds n
  samples column-major: n int64 ``t_ns`` then n values of each further column, little-endian.
- ``/preview``: a low-rate protobuf copy of the samples that Foxglove and Rerun decode.
- metadata ``workbench.session`` written first, ``workbench.session_end`` written last.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np

from workbench.errors import LogFormatError
from workbench.signals import Channel

BLOCK_SCHEMA = "workbench.SampleBlock"
BLOCK_ENCODING = "x-workbench-columns"
SESSION_FORMAT = "workbench-session/1"
SESSION_RECORD = "workbench.session"
END_RECORD = "workbench.session_end"
PROFILE = "workbench"


@dataclass(frozen=True)
class Column:
    name: str
    dtype: str
    unit: str
    role: str = ""
    description: str = ""

    @classmethod
    def of(cls, channel: Channel) -> Column:
        return cls(channel.name, channel.dtype, channel.unit, channel.role.value,
                   channel.description)


def schema_json(columns: tuple[Column, ...]) -> bytes:
    if not columns or columns[0].name != "t_ns" or columns[0].dtype != "<i8":
        raise LogFormatError("a block's first column must be t_ns (<i8)")
    return json.dumps({"format": BLOCK_ENCODING + "/1", "layout": "column-major",
                       "columns": [c.__dict__ for c in columns]}, indent=1).encode()


def parse_schema(data: bytes, *, where: str) -> tuple[Column, ...]:
    try:
        doc = json.loads(data)
        columns = tuple(Column(**{k: c.get(k, "") for k in ("name", "dtype", "unit", "role",
                                                            "description")})
                        for c in doc["columns"])
    except (ValueError, KeyError, TypeError) as exc:
        raise LogFormatError(f"{where}: block schema is not valid JSON columns ({exc})") from exc
    for c in columns:
        if c.dtype not in ("<i8", "<f8", "<f4", "<i4"):
            raise LogFormatError(f"{where}: column {c.name!r} has unsupported dtype {c.dtype!r}")
    if not columns or columns[0].name != "t_ns":
        raise LogFormatError(f"{where}: the first column of a block must be t_ns")
    return columns


def encode_block(columns: tuple[Column, ...], block: dict[str, np.ndarray]) -> bytes:
    n = len(block[columns[0].name])
    parts = []
    for c in columns:
        values = np.ascontiguousarray(block[c.name], dtype=c.dtype)
        if values.shape != (n,):
            raise LogFormatError(f"column {c.name!r} has shape {values.shape}, expected ({n},)")
        parts.append(values.tobytes())
    return b"".join(parts)


def row_bytes(columns: tuple[Column, ...]) -> int:
    return sum(np.dtype(c.dtype).itemsize for c in columns)


def decode_block(columns: tuple[Column, ...], data: bytes, *, where: str) -> list[np.ndarray]:
    width = row_bytes(columns)
    n, rest = divmod(len(data), width)
    if rest:
        raise LogFormatError(f"{where}: message of {len(data)} bytes is not a whole number of "
                             f"{width}-byte samples")
    out, offset = [], 0
    for c in columns:
        dt = np.dtype(c.dtype)
        out.append(np.frombuffer(data, dtype=dt, count=n, offset=offset))
        offset += n * dt.itemsize
    return out
