"""``--target c``: generate, syntax-check, compile, verify, then write the folder.

The folder appears only when the C compiled cleanly (``-std=c99 -pedantic -Wall -Wextra``,
no warning) and its replay agreed with the Python runtime within the bound; with
``--no-compile`` the sources are written alone and the manifest says they are unverified.
"""

from __future__ import annotations

import json
import subprocess
import time
from pathlib import Path

import numpy as np

from workbench.export import verify as V
from workbench.export.binding import FLAGS, CompileFailed, build, compiler
from workbench.export.cgen import Generated
from workbench.export.folder import staged, write_files
from workbench.export.readme import examples, readme
from workbench.provenance import sha256_file, stamp

FORMAT = "workbench-export/1"
SYNTAX = ("-std=c99", "-pedantic", "-Wall", "-Wextra", "-fsyntax-only")


def syntax_check(root: Path, gen: Generated, cc: str) -> None:
    """Every unit, the host helpers and the loop example compile without a warning."""
    names = [*gen.sources, "host/wb_host.c",
             *(["examples/loop.c"] if gen.top != "narmax" else ["examples/free_run.c"])]
    for name in names:
        proc = subprocess.run([cc, *SYNTAX, "-I", str(root), "-I", str(root / "host"),
                               str(root / name)], capture_output=True, text=True, timeout=60)
        if proc.returncode or proc.stderr.strip():
            first = proc.stderr.strip().splitlines()[0] if proc.stderr.strip() else ""
            raise CompileFailed(f"the generated {name} does not compile cleanly with {cc} "
                                f"-std=c99 (a bug of the generator; please report it): {first}")


def model_provenance(path: Path | None, model) -> dict | None:
    if model is None:
        return None
    files = {}
    if path is not None and Path(path).is_dir():
        files = {p.name: sha256_file(p) for p in sorted(Path(path).iterdir()) if p.is_file()}
    return {"path": str(path) if path else None, "family": model.family,
            "dataset": getattr(model, "artifact", {}).get("dataset", {}).get("id"),
            "rate_hz": float(model.rate_hz), "sha256": files}


def write_c(gen: Generated, out: Path, *, force: bool, compile: bool, manifest: dict,
            verify, rec_values: dict) -> dict:
    """Write ``gen`` to ``out`` as described above; ``verify(binding) -> result``."""
    started = time.perf_counter()
    cc = compiler() if compile else None
    with staged(out, force=force) as tmp:
        files = {**gen.files, **examples(gen, rec_values)}
        write_files(tmp, files)
        verified, binding = None, None
        if compile:
            syntax_check(tmp, gen, cc)
            binding = build(gen, tmp)
            verified = verify(binding)
            V.check(verified, manifest["what_short"])
        manifest |= {"verified": verified,
                     "compile": {"compiler": cc, "flags": list(FLAGS),
                                 "seconds": binding.seconds if binding else None}}
        extra = {name: "example (see its head)" for name in files if name.startswith("examples")}
        text = readme(gen, manifest, extra)
        (tmp / "README.md").write_text(text)
        manifest["files"] = {name: sha256_file(tmp / name) for name in
                             sorted([*files, "README.md"])}
        manifest["seconds"] = time.perf_counter() - started
        (tmp / "export.json").write_text(json.dumps(manifest, indent=1, default=_json))
    return manifest


def _json(value):
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def base_manifest(gen: Generated, *, title: str, what: str, what_short: str, **extra) -> dict:
    return {"format": FORMAT, "target": "c", "top": gen.top, "precision": gen.precision,
            "title": title, "what": what, "what_short": what_short,
            "sources_sha256": gen.digest(), **extra, **stamp()}
