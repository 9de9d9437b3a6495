"""Dataset versions on disk: ``datasets/NAME/vN/{manifest.json, data/split=…/part-…parquet}``.

Versions are immutable. A new one is built in a temporary folder beside the datasets
(``datasets/.tmp-PID-…``) and renamed into place while holding the dataset's lock file, so a
crash or a refused build never leaves half a version (nor an empty dataset folder), and two
concurrent builds of the same dataset get distinct version numbers (or, when their inputs are
identical, the same version). Each manifest has a hash sidecar (`manifest`), checked whenever
the version is opened; each data file's hash is checked whenever it is read (`views`).
"""

from __future__ import annotations

import fcntl
import json
import os
import re
import shutil
import uuid
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from workbench.datasets.manifest import SIDECAR, check_manifest, sidecar_state, sidecar_text
from workbench.datasets.spec import check_name
from workbench.errors import ConfigError, LogFormatError
from workbench.provenance import sha256_file
from workbench.workspace import Workspace

FORMAT = "workbench-dataset/1"
VERSION_DIR = re.compile(r"^v(\d+)$")


class DatasetNotFound(ConfigError, LookupError):
    """No dataset of that name, or no such version of it (the message lists what exists)."""


@dataclass(frozen=True)
class VersionRef:
    """One version on disk: dataset ``name``, ``version`` number N and its folder ``path``
    (``datasets/NAME/vN``)."""

    name: str
    version: int
    path: Path

    @property
    def id(self) -> str:
        """``NAME@vN``."""
        return f"{self.name}@v{self.version}"


class Store:
    """The dataset versions of a workspace (``datasets/``): list, resolve, build into place
    atomically, verify."""

    def __init__(self, workspace: Workspace):
        self.ws = workspace
        self.root = workspace.datasets

    def names(self) -> list[str]:
        """The datasets with at least one version, sorted."""
        if not self.root.is_dir():
            return []
        return sorted(p.name for p in self.root.iterdir() if p.is_dir() and self.versions(p.name))

    def versions(self, name: str) -> list[int]:
        """The version numbers of ``name``, ascending (empty if none)."""
        folder = self.root / name
        if not folder.is_dir():
            return []
        found = (VERSION_DIR.match(p.name) for p in folder.iterdir())
        return sorted(int(m.group(1)) for m in found if m)

    def resolve(self, ref: str) -> VersionRef:
        """``NAME`` (latest) or ``NAME@vN`` -> the version's folder."""
        name, _, version = ref.partition("@")
        check_name(name)
        versions = self.versions(name)
        if not versions:
            known = ", ".join(self.names()) or "none yet"
            raise DatasetNotFound(f"no dataset {name!r} in {self.root} (datasets: {known}); "
                                  f"create it with `workbench datasets create {name} --from LOG`")
        if not version:
            return VersionRef(name, versions[-1], self.root / name / f"v{versions[-1]}")
        m = VERSION_DIR.match(version)
        if not m:
            raise ConfigError(f"{ref!r}: a version is written NAME@vN, e.g. {name}@v1")
        n = int(m.group(1))
        if n not in versions:
            raise DatasetNotFound(f"dataset {name!r} has no version v{n}; it has "
                                  f"{', '.join(f'v{v}' for v in versions)}")
        return VersionRef(name, n, self.root / name / f"v{n}")

    def manifest(self, ref: VersionRef, *, check_hash: bool = True) -> dict[str, Any]:
        """The version's manifest, refused (`LogFormatError`) if it is not one this workbench
        reads or, with ``check_hash``, if it changed since the build."""
        path = ref.path / "manifest.json"
        try:
            raw = path.read_bytes()
            manifest = json.loads(raw)
        except (OSError, ValueError) as exc:
            raise LogFormatError(f"{path}: unreadable manifest ({exc})") from exc
        if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
            found = manifest.get("format") if isinstance(manifest, dict) else None
            raise LogFormatError(f"{path}: format {found!r} is not {FORMAT}; "
                                 "this workbench cannot read it")
        if check_hash and sidecar_state(ref.path, raw) == "changed":
            raise LogFormatError(f"{path}: changed since the build (its SHA-256 does not match "
                                 f"{SIDECAR}); `workbench datasets verify {ref.id}` says what "
                                 "else changed — rebuild the version from its sources")
        return check_manifest(manifest, path)

    def find(self, name: str, fingerprint: str) -> VersionRef | None:
        """The version of ``name`` built with this `fingerprint`, if any."""
        for v in self.versions(name):
            ref = VersionRef(name, v, self.root / name / f"v{v}")
            try:
                if self.manifest(ref).get("fingerprint") == fingerprint:
                    return ref
            except LogFormatError:
                continue
        return None

    def staging(self, name: str) -> Path:
        """A fresh temporary folder ``datasets/.tmp-PID-…-NAME``; stale ones of dead builds
        go. Nothing is created in ``datasets/NAME/`` until a version is published."""
        self.root.mkdir(parents=True, exist_ok=True)
        for old in [*self.root.glob(".tmp-*"), *self.root.glob("*/.tmp-*")]:
            pid = old.name.split("-")[1]
            if pid.isdigit() and not _alive(int(pid)):
                shutil.rmtree(old, ignore_errors=True)
        tmp = self.root / f".tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}-{name}"
        tmp.mkdir()
        return tmp

    def discard(self, staged: Path, *, root_existed: bool) -> None:
        """Remove a failed build's staging folder, and ``datasets/`` if the build made it."""
        shutil.rmtree(staged, ignore_errors=True)
        if not root_existed:
            try:
                self.root.rmdir()  # only if empty: a concurrent build may be using it
            except OSError:
                pass

    @contextmanager
    def locked(self, name: str):
        """Hold ``datasets/NAME/.lock`` exclusively (flock) for the ``with`` block."""
        folder = self.root / name
        folder.mkdir(parents=True, exist_ok=True)
        with open(folder / ".lock", "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            try:
                yield
            finally:
                fcntl.flock(lock, fcntl.LOCK_UN)

    def publish(self, name: str, staged: Path, manifest: dict[str, Any]) -> tuple[VersionRef, bool]:
        """Give ``staged`` the next version number, unless an identical version exists.

        Returns (version, created)."""
        with self.locked(name):
            existing = self.find(name, manifest["fingerprint"])
            if existing is not None:
                shutil.rmtree(staged, ignore_errors=True)
                return existing, False
            version = (self.versions(name) or [0])[-1] + 1
            ref = VersionRef(name, version, self.root / name / f"v{version}")
            manifest = {**manifest, "id": ref.id, "name": name, "version": version}
            raw = json.dumps(manifest, indent=1, default=str).encode()
            (staged / "manifest.json").write_bytes(raw)
            (staged / SIDECAR).write_text(sidecar_text(raw))
            os.rename(staged, ref.path)
            return ref, True

    def verify(self, ref: VersionRef) -> tuple[list[str], list[str]]:
        """(problems, notes): the manifest against its sidecar hash and its own tallies, the
        data files re-hashed and their row counts read, the sources re-hashed."""
        problems, notes = [], []
        raw = (ref.path / "manifest.json").read_bytes() if (ref.path / "manifest.json").is_file() \
            else b""
        state = sidecar_state(ref.path, raw)
        if state == "changed":
            problems.append(f"{ref.id}: manifest.json changed since the build (SHA-256 "
                            f"mismatch with {SIDECAR})")
        elif state == "missing":
            notes.append(f"{ref.id} has no {SIDECAR} (built before manifests were hashed); "
                         "the manifest was cross-checked, not hashed")
        try:
            manifest = self.manifest(ref, check_hash=False)
        except LogFormatError as exc:
            return problems + [f"{ref.id}: {exc}"], notes
        problems += _verify_data(ref, manifest)
        for source in manifest["sources"]:
            path = self.ws.input(source["path"])
            if not path.is_file():
                notes.append(f"source {source['path']} is gone; the version stands on its own")
            elif sha256_file(path) != source["sha256"]:
                problems.append(f"{ref.id}: source {source['path']} changed since the build "
                                "(SHA-256 mismatch); build a new version from it")
        return problems, notes


def _verify_data(ref: VersionRef, manifest: dict[str, Any]) -> list[str]:
    """Every data file present, unchanged, holding the rows the manifest says; no others."""
    import polars as pl

    problems = []
    for part in manifest["segments"]:
        path = ref.path / part["file"]
        if not path.is_file():
            problems.append(f"{ref.id}: data file {part['file']} is missing")
            continue
        if sha256_file(path) != part["sha256"]:
            problems.append(f"{ref.id}: data file {part['file']} changed (SHA-256 mismatch)")
        try:
            rows = pl.scan_parquet(path).select(pl.len()).collect().item()
        except (pl.exceptions.PolarsError, OSError) as exc:
            problems.append(f"{ref.id}: data file {part['file']} is unreadable ({exc})")
            continue
        if rows != part["rows"]:
            problems.append(f"{ref.id}: data file {part['file']} holds {rows} rows, the "
                            f"manifest says {part['rows']}")
    listed = {p["file"] for p in manifest["segments"]}
    for path in sorted((ref.path / "data").rglob("*.parquet")):
        rel = str(path.relative_to(ref.path))
        if rel not in listed:
            problems.append(f"{ref.id}: unexpected data file {rel}")
    return problems


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True
