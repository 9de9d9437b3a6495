"""The one documented plugin door: ``--plant py:MODULE:CLASS`` (docs/plants.md)."""

from __future__ import annotations

import importlib
import inspect
import sys
from pathlib import Path
from typing import Any

from workbench.errors import ConfigError, UnknownPlantError
from workbench.plants.conformance import check_protocol


def load_plugin(spec: str, kwargs: dict[str, Any], rate_hz: float | None):
    """Import ``MODULE``, build ``CLASS(**kwargs)`` (plus ``rate_hz`` if it takes one).

    The current directory is importable, so a ``my_plant.py`` beside the user works.
    """
    _, _, target = spec.partition(":")
    module_name, sep, class_name = target.partition(":")
    if not sep or not module_name or not class_name:
        raise UnknownPlantError(f"plant {spec!r}: a plugin is named py:MODULE:CLASS, "
                                "e.g. py:my_plant:MyPlant")
    cwd = str(Path.cwd())
    if cwd not in sys.path:
        sys.path.insert(0, cwd)
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise UnknownPlantError(f"plant {spec!r}: cannot import module {module_name!r} ({exc}); "
                                "is it on PYTHONPATH or in the current directory?") from exc
    cls = getattr(module, class_name, None)
    if cls is None or not callable(cls):
        raise UnknownPlantError(f"plant {spec!r}: module {module_name!r} has no class "
                                f"{class_name!r}")
    params = _parameters(cls)
    if rate_hz is not None:
        if "rate_hz" in params or _takes_kwargs(cls):
            kwargs = {**kwargs, "rate_hz": rate_hz}
    unknown = [k for k in kwargs if params and k not in params and not _takes_kwargs(cls)]
    if unknown:
        raise ConfigError(f"plant {spec!r}: {class_name} takes no argument "
                          f"{', '.join(map(repr, unknown))}; it takes {', '.join(params) or 'none'}")
    try:
        plant = cls(**kwargs)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"plant {spec!r}: {class_name}({_fmt(kwargs)}) failed: {exc}") from exc
    check_protocol(plant, what=f"plugin {spec}")
    if rate_hz is not None and abs(plant.info.rate_hz - rate_hz) > 1e-9 * rate_hz:
        raise ConfigError(f"plant {spec!r} runs at {plant.info.rate_hz} Hz and takes no rate_hz "
                          f"argument; drop --rate or give {class_name} a rate_hz parameter")
    return plant


def _parameters(cls) -> list[str]:
    try:
        sig = inspect.signature(cls)
    except (TypeError, ValueError):
        return []
    return [n for n, p in sig.parameters.items()
            if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)]


def _takes_kwargs(cls) -> bool:
    try:
        sig = inspect.signature(cls)
    except (TypeError, ValueError):
        return True
    return any(p.kind is p.VAR_KEYWORD for p in sig.parameters.values())


def _fmt(kwargs: dict[str, Any]) -> str:
    return ", ".join(f"{k}={v!r}" for k, v in kwargs.items())
