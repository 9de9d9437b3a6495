"""A version's ``manifest.json``: its hash sidecar and the shape every reader relies on.

Dataset versions travel between people, so a manifest is untrusted input like any other file.
`check_manifest` refuses one whose fields are missing, of the wrong type, inconsistent with
each other (split tallies against their segments) or naming a data file outside the version's
``data/`` folder; the sidecar ``manifest.json.sha256`` (``sha256sum -c`` format), written
beside it when the version is published, shows whether the manifest changed since the build.
"""

from __future__ import annotations

import hashlib
import math
import re
from pathlib import Path
from typing import Any

from workbench.datasets.spec import SPLITS
from workbench.errors import LogFormatError

SIDECAR = "manifest.json.sha256"
HEX64 = re.compile(r"^[0-9a-f]{64}$")
PART = re.compile(r"^data/split=(train|val|test)/part-[0-9]{1,9}\.parquet$")


def sidecar_text(manifest_bytes: bytes) -> str:
    """The sidecar's line for ``manifest_bytes``: ``<sha256 hex>  manifest.json``."""
    return f"{hashlib.sha256(manifest_bytes).hexdigest()}  manifest.json\n"


def sidecar_state(folder: Path, manifest_bytes: bytes) -> str:
    """``"ok"``, ``"changed"`` or ``"missing"`` (a version built before sidecars existed)."""
    path = folder / SIDECAR
    try:
        recorded = path.read_text().split()[0] if path.is_file() else None
    except (OSError, UnicodeDecodeError, IndexError):
        recorded = ""
    if recorded is None:
        return "missing"
    return "ok" if recorded == hashlib.sha256(manifest_bytes).hexdigest() else "changed"


def _fail(where: Path, what: str) -> None:
    raise LogFormatError(f"{where}: {what}; the version is damaged or was edited — rebuild it "
                         "with `workbench datasets create`")


def _int(value: Any, minimum: int = 0) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= minimum


def _number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) \
        and math.isfinite(value)


def _dicts(where: Path, manifest: dict, key: str, kind: type) -> Any:
    value = manifest.get(key)
    if not isinstance(value, kind):
        _fail(where, f"'{key}' is {type(value).__name__}, expected {kind.__name__}")
    if kind is list and not all(isinstance(v, dict) for v in value):
        _fail(where, f"'{key}' holds something other than objects")
    return value


def check_manifest(manifest: Any, where: Path) -> dict[str, Any]:
    """Return ``manifest`` if every field a reader uses is there and consistent, else refuse
    with `LogFormatError` naming the field."""
    if not isinstance(manifest, dict):
        _fail(where, "not a JSON object")
    if not (_number(manifest.get("rate_hz")) and manifest["rate_hz"] > 0):
        _fail(where, f"rate_hz {manifest.get('rate_hz')!r} is not a positive number")
    columns = _dicts(where, manifest, "columns", list)
    if not columns or columns[0].get("name") != "t_ns" or not all(
            isinstance(c.get("name"), str) and isinstance(c.get("unit", ""), str)
            for c in columns):
        _fail(where, "'columns' must list t_ns first, then named channels with units")
    if not isinstance(manifest.get("fingerprint"), str):
        _fail(where, "'fingerprint' is missing")
    _check_segments(manifest, where)
    for source in _dicts(where, manifest, "sources", list):
        if not (isinstance(source.get("path"), str) and HEX64.match(str(source.get("sha256")))
                and _int(source.get("rows"))):
            _fail(where, f"source {source.get('path')!r} lacks a path, a SHA-256 or a row count")
    if not isinstance(manifest.get("created_utc", ""), str):
        _fail(where, "'created_utc' is not a date")
    stats = manifest.get("statistics")
    if not (isinstance(stats, dict) and isinstance(stats.get("columns"), dict) and all(
            isinstance(st, dict) and all(_number(v) for v in st.values())
            for st in stats["columns"].values())):
        _fail(where, "'statistics' must hold finite numbers per column")
    return manifest


def _check_segments(manifest: dict, where: Path) -> None:
    segments = _dicts(where, manifest, "segments", list)
    splits = _dicts(where, manifest, "splits", dict)
    for part in segments:
        file, split = part.get("file"), part.get("split")
        if not (isinstance(file, str) and PART.match(file) and file.split("/")[1] ==
                f"split={split}"):
            _fail(where, f"segment {part.get('id')!r} names the data file {file!r}, not a "
                         "data/split=SPLIT/part-N.parquet of its own split")
        if not (_int(part.get("id")) and _int(part.get("rows"), 2)
                and HEX64.match(str(part.get("sha256")))
                and ("crc32" not in part or (_int(part["crc32"]) and part["crc32"] < 2**32))):
            _fail(where, f"segment {part.get('id')!r} lacks an id, a row count ≥ 2, a SHA-256 "
                         "or a valid CRC-32")
    if set(splits) != set(SPLITS):
        _fail(where, f"'splits' has {', '.join(map(str, splits))}, not {', '.join(SPLITS)}")
    for name in SPLITS:
        entry = splits[name]
        mine = [p for p in segments if p["split"] == name]
        if not isinstance(entry, dict) or entry.get("segments") != [p["id"] for p in mine] \
                or entry.get("rows") != sum(p["rows"] for p in mine):
            _fail(where, f"split {name!r} does not tally with its segments (rows "
                         f"{entry.get('rows') if isinstance(entry, dict) else entry!r}, "
                         f"segments sum to {sum(p['rows'] for p in mine)})")
