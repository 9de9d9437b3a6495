"""What each stage reads and writes, and the content hashes that decide whether it re-runs.

A stage's inputs and outputs are read off its own command line through what its command
declares (`workbench.pipeline.recipe_model.Io`, beside the command's own arguments): the options (or
positional arguments, ``ARGS``) that name a file, a folder or a dataset version.
A file hashes to its SHA-256; a folder (a model) to the hash of its files' names and hashes; a
dataset ``NAME[@vN]`` to the hash of the version's manifest, which itself lists the SHA-256 of
every Parquet file and of every source log.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable, Iterable
from pathlib import Path

from workbench.composition.plants import MODEL, RIG
from workbench.datasets.store import Store
from workbench.errors import ConfigError
from workbench.pipeline.recipe_model import ARGS, Io, Stage
from workbench.provenance import sha256_file
from workbench.workspace import Workspace

LIVE = (RIG,)  # a real device: what it does is not a function of the command line


def _values(stage: Stage, key: str) -> list[str]:
    return list(stage.args) if key == ARGS else stage.values(key)


def _as_path(value: str) -> str | None:
    """The path a value names, or None for one that names none (``sine``, ``p753``)."""
    for prefix in ("file:", MODEL):
        if value.startswith(prefix):
            return value[len(prefix):]
    if not value or ":" in value:
        return None
    return value


def inputs(stage: Stage, io: Io | None) -> tuple[list[str], list[str]]:
    """(paths, dataset refs) a stage reads, from its command's declaration. For ``view``, a
    positional that is not a path on disk is a dataset reference."""
    io = io or Io()
    paths, refs = [], []
    for key in io.reads:
        for value in _values(stage, key):
            if key in ("reference", "plant") and not value.startswith(("file:", MODEL)):
                continue
            if (p := _as_path(value)) is not None:
                paths.append(p)
    for key in io.datasets:
        refs += _values(stage, key)
    for item in stage.values("set"):
        key, _, value = item.partition("=")
        if key.rpartition(".")[2] in io.set_models and value:
            paths.append(value)
    return paths, refs


def outputs(stage: Stage, io: Io | None) -> list[str]:
    """What a stage writes: paths, and ``dataset:NAME`` for a dataset version."""
    return stage.writes(io)


def cacheable(stage: Stage, io: Io | None) -> bool:
    """Whether a stage's outcome is a function of its command line and inputs: not on a real
    device, and only for commands that declare what they read (inspections just run again)."""
    return io is not None and not any(v.startswith(LIVE) for v in stage.values("plant"))


def hash_tree(path: Path) -> str:
    if path.is_file():
        return sha256_file(path)
    digest = hashlib.sha256()
    for f in sorted(p for p in path.rglob("*") if p.is_file() and not p.name.startswith(".")):
        digest.update(f"{f.relative_to(path)}\0{sha256_file(f)}\n".encode())
    return digest.hexdigest()


class Hasher:
    """Content hashes of the artifacts a stage names, resolved in one workspace."""

    def __init__(self, ws: Workspace):
        self.ws = ws
        self.store = Store(ws)

    def path(self, value: str) -> str | None:
        p = self.ws.input(value)
        return hash_tree(p) if p.exists() else None

    def dataset(self, ref: str) -> str | None:
        try:
            version = self.store.resolve(ref)
        except ConfigError:
            return None
        return f"{version.id}:{sha256_file(version.path / 'manifest.json')}"

    def artifact(self, value: str) -> str | None:
        """An output (a path, or ``dataset:NAME``) as it is on disk now; None if missing."""
        if value.startswith("dataset:"):
            return self.dataset(value[len("dataset:"):])
        return self.path(value)

    def stage_inputs(self, stage: Stage, io: Io | None) -> dict[str, str | None]:
        paths, refs = inputs(stage, io)
        found = {p: self.path(p) for p in paths}
        for ref in refs:
            found[f"dataset:{ref}"] = self.dataset(ref)
        if stage.verb == "view":  # a positional that is no file is a dataset version
            for p in list(found):
                if found[p] is None and (h := self.dataset(p)) is not None:
                    del found[p]
                    found[f"dataset:{p}"] = h
        return found


def missing_inputs(stages: Iterable[Stage], exists: Callable[[str], bool],
                   io: Callable[[Stage], Io | None]) -> tuple[Stage, str] | None:
    """The first input that is neither on disk now nor written by an earlier stage."""
    produced: set[str] = set()
    for stage in stages:
        paths, refs = inputs(stage, io(stage))
        for p in paths:
            made = p in produced or any(p.startswith(f"{out.rstrip('/')}/") for out in produced)
            if not made and not exists(p):
                if stage.verb == "view" and f"dataset:{p.partition('@')[0]}" in produced:
                    continue
                if stage.verb == "view" and exists(f"dataset:{p}"):
                    continue
                return stage, p
        for ref in refs:
            if f"dataset:{ref.partition('@')[0]}" not in produced and not exists(f"dataset:{ref}"):
                return stage, ref
        for out in outputs(stage, io(stage)):
            produced.add(out.partition("@")[0] if out.startswith("dataset:") else out)
    return None


def _names(value: str) -> set[str]:
    """What an input value may be made as: the path, or (``NAME[@vN]``) the dataset."""
    return {value, f"dataset:{value.partition('@')[0]}"}


def dependencies(stages: list[Stage], io: Callable[[Stage], Io | None]) -> dict[str, set[str]]:
    """For each stage, the earlier stages it must wait for: those that write what it reads
    (a path, a file inside a folder written, a dataset), that write what it writes or read
    what it writes (so the file order of two writers holds), every earlier stage for a
    background server or an inspection (which declares no files), every server before it
    (it may talk to them), and every earlier stage on a real device (one device, one user)."""
    deps: dict[str, set[str]] = {}
    seen: list[tuple[Stage, set[str], set[str]]] = []  # (stage, reads, writes)
    for stage in stages:
        paths, refs = inputs(stage, io(stage))
        reads = {n for v in paths for n in _names(v)} | {f"dataset:{r.partition('@')[0]}"
                                                        for r in refs}
        writes = {o.partition("@")[0] for o in outputs(stage, io(stage))}
        live = not cacheable(stage, io(stage)) and io(stage) is not None
        mine: set[str] = set()
        for earlier, their_reads, their_writes in seen:
            inside = any(r.startswith(f"{w.rstrip('/')}/") for r in reads for w in their_writes)
            if (stage.background or io(stage) is None or earlier.background
                    or reads & their_writes or inside or writes & (their_writes | their_reads)
                    or live and not cacheable(earlier, io(earlier))):
                mine.add(earlier.name)
        deps[stage.name] = mine
        seen.append((stage, reads, writes))
    return deps
