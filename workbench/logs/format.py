"""The on-disk contract of a session log (docs/log-format.md is its prose form).

A session log (format `SESSION_FORMAT`) is an MCAP file:
- metadata ``workbench.session`` first, then the schemas and channels, then chunks of messages,
  then metadata ``workbench.session_end`` after the last chunk, then the summary and footer;
- ``/samples`` (and any other block topic): protobuf ``workbench.SampleBlock``, one packed
  repeated field per column (`workbench.logs.blocks`); the channel's metadata
  ``workbench.columns`` names each column, its protobuf field, unit, role and dtype;
- ``/preview``: a low-rate anti-aliased protobuf copy of ``/samples`` (`workbench.logs.preview`).

Logs of format ``workbench-session/1`` carried blocks in the custom ``x-workbench-columns``
encoding (`parse_legacy_schema`, `decode_legacy_block`); they are still read.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass

import numpy as np

from workbench.errors import LogFormatError
from workbench.signals import Channel

BLOCK_SCHEMA = "workbench.SampleBlock"
BLOCK_ENCODING = "protobuf"
LEGACY_ENCODING = "x-workbench-columns"
COLUMNS_KEY = "workbench.columns"  # channel metadata: JSON list of the columns
SESSION_FORMAT = "workbench-session/2"
SESSION_RECORD = "workbench.session"
END_RECORD = "workbench.session_end"
PROFILE = "workbench"
DTYPES = ("<i8", "<f8", "<f4", "<i4")


@dataclass(frozen=True)
class Column:
    """One column of a block topic: ``name`` as the workbench spells it (``ctl.cost``),
    ``field`` the protobuf identifier it is stored under (``ctl_cost``).

    Attributes
    ----------
    name : str
        The column's name in a frame (``t_ns``, ``command``, ``displacement``, ``ctl.cost``).
    dtype : str
        Its numpy dtype, one of `DTYPES` (``"<i8"`` for ``t_ns``, mostly ``"<f8"``).
    unit : str
        The unit of its values as the channel declares it (``ns``, ``V``, ``um``; ``""``
        for a dimensionless column).
    role : str
        The `workbench.signals.Role` value (``time``, ``command``, ``measurement``, …).
    description : str
        Free text carried into the log for readers.
    field : str
        The protobuf field it is stored under (`field_names`); ``""`` for a format-1 log.
    """

    name: str
    dtype: str
    unit: str
    role: str = ""
    description: str = ""
    field: str = ""

    @classmethod
    def of(cls, channel: Channel, field: str = "") -> Column:
        """The column of ``channel`` (`workbench.signals.Channel`), stored under ``field``."""
        return cls(channel.name, channel.dtype, channel.unit, channel.role.value,
                   channel.description, field)

    def as_dict(self) -> dict[str, str]:
        """The six fields by name, as the channel metadata stores them."""
        return dict(self.__dict__)


_NOT_IDENT = re.compile(r"[^A-Za-z0-9_]")


def field_names(names: list[str]) -> list[str]:
    """Protobuf identifiers for ``names``, one-to-one: every character outside
    ``[A-Za-z0-9_]`` becomes ``_``, a leading digit gets ``f_``, and a name that would collide
    with an earlier one — or share its JSON name, which protobuf refuses — gets ``_2``, ``_3``…
    """
    out: list[str] = []
    taken: set[str] = set()
    for name in names:
        base = _NOT_IDENT.sub("_", name) or "f"
        if base[0].isdigit():
            base = "f_" + base
        candidate, k = base, 2
        while candidate in out or _json_name(candidate) in taken:
            candidate, k = f"{base}_{k}", k + 1
        out.append(candidate)
        taken.add(_json_name(candidate))
    return out


def _json_name(field: str) -> str:
    """protobuf's default JSON name: drop each ``_`` and upper-case the letter after it."""
    parts = field.split("_")
    return parts[0] + "".join(p[:1].upper() + p[1:] for p in parts[1:])


def columns_for(channels: tuple[Channel, ...]) -> tuple[Column, ...]:
    """The columns of a block topic with their protobuf field names; the first is ``t_ns``."""
    if not channels or channels[0].name != "t_ns" or channels[0].dtype != "<i8":
        raise LogFormatError("a block's first column must be t_ns (<i8)")
    names = [c.name for c in channels]
    if len(set(names)) != len(names):
        raise LogFormatError(f"a block names a column twice: {names}")
    for c in channels:
        if c.dtype not in DTYPES:
            raise LogFormatError(f"column {c.name!r} has dtype {c.dtype!r}; use one of "
                                 f"{', '.join(DTYPES)}")
    return tuple(Column.of(c, f) for c, f in zip(channels, field_names(names)))


def columns_metadata(columns: tuple[Column, ...]) -> dict[str, str]:
    """The channel metadata that carries the columns (names, units, roles) beside the schema."""
    return {COLUMNS_KEY: json.dumps([c.as_dict() for c in columns])}


def parse_columns(text: str, *, where: str) -> tuple[Column, ...]:
    """Columns from JSON (a list, or the legacy ``{"columns": [...]}`` object), checked."""
    try:
        doc = json.loads(text)
        items = doc["columns"] if isinstance(doc, dict) else doc
        columns = tuple(Column(**{k: str(c.get(k, "")) for k in ("name", "dtype", "unit", "role",
                                                                 "description", "field")})
                        for c in items)
    except (ValueError, KeyError, TypeError, AttributeError, RecursionError) as exc:
        raise LogFormatError(f"{where}: the block columns are not valid JSON ({exc})") from exc
    for c in columns:
        if c.dtype not in DTYPES:
            raise LogFormatError(f"{where}: column {c.name!r} has unsupported dtype {c.dtype!r}")
    if not columns or columns[0].name != "t_ns" or columns[0].dtype != "<i8":
        raise LogFormatError(f"{where}: the first column of a block must be t_ns (<i8)")
    if len({c.name for c in columns}) != len(columns):
        raise LogFormatError(f"{where}: a column name appears twice")
    return columns


# format 1 (x-workbench-columns), read only ------------------------------------------------

def parse_legacy_schema(data: bytes, *, where: str) -> tuple[Column, ...]:
    """The columns a format-1 schema declares (UTF-8 JSON; `parse_columns` checks them);
    ``where`` names the log and topic in an error."""
    try:
        text = bytes(data).decode()
    except UnicodeDecodeError as exc:
        raise LogFormatError(f"{where}: block schema is not UTF-8 JSON ({exc})") from exc
    return parse_columns(text, where=where)


def decode_legacy_block(columns: tuple[Column, ...], data, *, where: str) -> list[np.ndarray]:
    """A format-1 message: n ``t_ns`` then n values of each further column, little-endian.

    Parameters
    ----------
    columns : tuple of Column
        The topic's columns (`parse_legacy_schema`), ``t_ns`` first.
    data : bytes or memoryview
        One message's payload.
    where : str
        The log and message, to prefix an error.

    Returns
    -------
    list of ndarray
        One (n,) array per column, in column order, in the column's dtype and unit
        (``t_ns`` int64 ns); read-only views of ``data``.
    """
    width = sum(np.dtype(c.dtype).itemsize for c in columns)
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
