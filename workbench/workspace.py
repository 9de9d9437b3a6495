"""Where ``runs/``, ``datasets/`` and ``models/`` live, for every verb alike.

The workspace is ``--workspace DIR`` if given, else ``$WORKBENCH_HOME``, else the current
directory. Relative paths on the command line are taken from the workspace; an input that is
not there but exists relative to the current directory is taken from there instead, so
``workbench import ~/data.csv`` and ``workbench import data.csv`` both do what one expects.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

ENV = "WORKBENCH_HOME"


@dataclass(frozen=True)
class Workspace:
    root: Path

    @classmethod
    def resolve(cls, option: str | os.PathLike | None = None) -> Workspace:
        chosen = option if option is not None else os.environ.get(ENV) or Path.cwd()
        return cls(Path(chosen).expanduser().resolve())

    @property
    def runs(self) -> Path:
        return self.root / "runs"

    @property
    def datasets(self) -> Path:
        return self.root / "datasets"

    @property
    def models(self) -> Path:
        return self.root / "models"

    def output(self, path: str | os.PathLike) -> Path:
        """An output path: relative ones land in the workspace."""
        p = Path(path).expanduser()
        return p if p.is_absolute() else self.root / p

    def input(self, path: str | os.PathLike) -> Path:
        """An input path: the workspace first, then the current directory."""
        p = Path(path).expanduser()
        if p.is_absolute():
            return p
        inside = self.root / p
        if inside.exists() or not p.exists():
            return inside
        return p.resolve()

    def relative(self, path: Path) -> str:
        """How a manifest records a path: relative to the workspace when inside it."""
        try:
            return str(Path(path).resolve().relative_to(self.root))
        except ValueError:
            return str(Path(path).resolve())
