"""Where a recipe comes from: a path, or the bare name of a recipe shipped with the package.

The recipes of ``pipelines/`` (the documented folder of the checkout) are package data too
(``workbench/recipes`` links to it), so ``workbench run quickstart`` works wherever the
package is installed, not only inside a checkout.
"""

from __future__ import annotations

import os
from importlib import resources
from pathlib import Path

from workbench.errors import ConfigError

SUFFIX = ".toml"


def packaged() -> dict[str, Path]:
    """The recipes shipped with the package: ``{name: path}``, sorted by name."""
    root = resources.files("workbench") / "recipes"
    if not root.is_dir():
        return {}
    found = {Path(str(f)).stem: Path(str(f)) for f in root.iterdir() if f.name.endswith(SUFFIX)}
    return dict(sorted(found.items()))


def locate(given: str | os.PathLike, inside: Path | None = None) -> Path:
    """The recipe file ``given`` names.

    A path that exists (as given, or relative to the workspace ``inside``) is that file; a bare
    name (``quickstart`` or ``quickstart.toml``, no folder) that is no such file is the packaged
    recipe of that name. Anything else is refused, listing the packaged recipes.
    """
    path = Path(given).expanduser()
    candidates = [path] + ([inside / path] if inside is not None and not path.is_absolute()
                           else [])
    for candidate in candidates:
        if candidate.exists():
            return candidate
    shipped = packaged()
    bare = path.parent == Path(".") and not path.is_absolute()
    name = path.name[:-len(SUFFIX)] if path.name.endswith(SUFFIX) else path.name
    if bare and name in shipped:
        return shipped[name]
    names = ", ".join(shipped) or "none"
    if bare:
        raise ConfigError(f"no recipe {str(given)!r}: not a file here and not a packaged recipe "
                          f"(packaged: {names}); give a path to a .toml recipe")
    raise ConfigError(f"cannot read recipe {path}: no such file (packaged recipes, by bare "
                      f"name: {names})")
