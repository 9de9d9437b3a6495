"""Config is data: frozen dataclasses, overridden by ``key=value`` strings from the command line.

`parse_assignments` turns ``["payload_g=260", "sensor.noise_nm_rms=2"]`` into typed values;
`override` applies dotted paths to nested frozen dataclasses and refuses unknown keys by
listing the ones that exist.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from collections.abc import Iterable, Mapping
from typing import Any

from workbench.errors import ConfigError


def parse_value(text: str) -> Any:
    """Parse a command-line value: bool, int, float, ``none``, a ``a,b`` list, else a string."""
    lowered = text.strip().lower()
    if lowered in ("true", "yes", "on"):
        return True
    if lowered in ("false", "no", "off"):
        return False
    if lowered in ("none", "null"):
        return None
    if "," in text:
        return [parse_value(part) for part in text.split(",")]
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def parse_assignments(items: Iterable[str], *, option: str, raw: bool = False) -> dict[str, Any]:
    """``["a=1", "b.c=x"]`` -> ``{"a": 1, "b.c": "x"}``; ``option`` names the flag in errors.

    Values are parsed with `parse_value` (kept as text with ``raw``); a NaN or an infinity is
    refused: no option of the workbench means anything by one.
    """
    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"{option} {item!r}: expected KEY=VALUE, e.g. {option} payload_g=260")
        parsed = value if raw else parse_value(value)
        for number in parsed if isinstance(parsed, list) else [parsed]:
            if isinstance(number, float) and not math.isfinite(number):
                raise ConfigError(f"{option} {item!r}: {value.strip()} is not a finite number; "
                                  "give a finite value")
        out[key.strip()] = parsed
    return out


def _coerce(value: Any, annotation: Any, where: str) -> Any:
    origin = typing.get_origin(annotation)
    args = typing.get_args(annotation)
    if origin in (typing.Union, getattr(__import__("types"), "UnionType", None)):
        if value is None and type(None) in args:
            return None
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _coerce(value, arg, where)
            except ConfigError:
                continue
        raise ConfigError(f"{where}: {value!r} is not a valid {annotation}")
    if annotation is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: expected a number, got {value!r}")
        if not math.isfinite(float(value)) and not math.isinf(float(value)):
            raise ConfigError(f"{where}: expected a finite number, got {value!r}")
        return float(value)
    if annotation is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected an integer, got {value!r}")
        return value
    if annotation is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true or false, got {value!r}")
        return value
    if annotation is str:
        return str(value)
    if origin is tuple:
        items = value if isinstance(value, (list, tuple)) else [value]
        inner = args[0] if args else Any
        return tuple(_coerce(v, inner, where) for v in items)
    return value


def override(obj: Any, changes: Mapping[str, Any], *, what: str) -> Any:
    """Return a copy of the frozen dataclass ``obj`` with dotted-path ``changes`` applied.

    ``what`` names the object in error messages (e.g. ``"plant p753"``).
    """
    return _override(obj, {_resolve_leaf(obj, k): v for k, v in changes.items()}, what, "")


def _override(obj: Any, changes: Mapping[str, Any], what: str, prefix: str) -> Any:
    nested: dict[str, dict[str, Any]] = {}
    direct: dict[str, Any] = {}
    fields = {f.name for f in dataclasses.fields(obj)}
    hints = typing.get_type_hints(type(obj))
    for key, value in changes.items():
        head, _, rest = key.partition(".")
        if head not in fields:
            known = ", ".join(prefix + p for p in sorted(_paths(obj)))
            raise ConfigError(f"{what}: unknown parameter {prefix + key!r}; known: {known}")
        current = getattr(obj, head)
        if rest:
            if not dataclasses.is_dataclass(current):
                raise ConfigError(f"{what}: {prefix + head!r} has no fields to set")
            nested.setdefault(head, {})[rest] = value
        elif dataclasses.is_dataclass(current):
            raise ConfigError(f"{what}: {prefix + key!r} is a group; set one of its fields, "
                              f"e.g. {prefix}{key}.{dataclasses.fields(current)[0].name}=…")
        else:
            direct[head] = _coerce(value, hints[head], f"{what}: {prefix + key}")
    for head, sub in nested.items():
        direct[head] = _override(getattr(obj, head), sub, what, f"{prefix}{head}.")
    try:
        return dataclasses.replace(obj, **direct)  # the dataclass validates itself
    except ConfigError as exc:
        raise ConfigError(f"{what}: {prefix}{exc}") from None


def _resolve_leaf(obj: Any, key: str) -> str:
    """Let an unambiguous leaf name stand for its full path (``payload_g`` ->
    ``mechanics.payload_g``)."""
    if "." in key or key in {f.name for f in dataclasses.fields(obj)}:
        return key
    matches = [p for p in _paths(obj) if p.endswith("." + key)]
    if len(matches) > 1:
        raise ConfigError(f"parameter {key!r} is ambiguous: say {' or '.join(matches)}")
    return matches[0] if matches else key


def _paths(obj: Any, prefix: str = "") -> list[str]:
    out = []
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if dataclasses.is_dataclass(value):
            out.extend(_paths(value, f"{prefix}{f.name}."))
        else:
            out.append(prefix + f.name)
    return out


def to_dict(obj: Any) -> dict[str, Any]:
    """A JSON-friendly dict of a (nested) dataclass; infinities become strings."""
    def clean(value: Any) -> Any:
        if isinstance(value, float) and math.isinf(value):
            return "inf" if value > 0 else "-inf"
        if isinstance(value, dict):
            return {k: clean(v) for k, v in value.items()}
        if isinstance(value, (list, tuple)):
            return [clean(v) for v in value]
        return value
    return clean(dataclasses.asdict(obj))
