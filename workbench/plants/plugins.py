"""The one documented plugin door: ``--plant py:MODULE:CLASS`` (docs/plants.md)."""

from __future__ import annotations

import importlib
import inspect
import sys
from pathlib import Path
from typing import Any

from workbench.errors import ConfigError, PlantError, ProtocolError, UnknownPlantError
from workbench.plants.conformance import REQUIRED, check_protocol


def load_plugin(spec: str, kwargs: dict[str, Any], rate_hz: float | None):
    """Import ``MODULE``, check ``CLASS`` is a Plant class, build ``CLASS(**kwargs)`` (plus
    ``rate_hz`` if it takes one).

    ``MODULE`` comes from the installed packages and ``PYTHONPATH`` first, then the current
    directory (appended, never put ahead of them: a ``numpy.py`` in a shared folder must not
    shadow numpy), so a ``my_plant.py`` beside the user works. Nothing is constructed until
    the class has every method of the Plant protocol: a spec naming any other callable
    (``py:subprocess:Popen``) is refused without being called.

    Parameters
    ----------
    spec : str
        ``py:MODULE:CLASS``.
    kwargs : dict
        Constructor arguments (``--plant-arg key=value``).
    rate_hz : float or None
        The control rate asked for, Hz, passed as ``rate_hz`` if the class takes it; a
        plant that runs at another rate and takes none is refused.

    Returns
    -------
    Plant
        The constructed plant, checked by `check_protocol`.
    """
    _, _, target = spec.partition(":")
    module_name, sep, class_name = target.partition(":")
    if not sep or not module_name or not class_name:
        raise UnknownPlantError(f"plant {spec!r}: a plugin is named py:MODULE:CLASS, "
                                "e.g. py:my_plant:MyPlant")
    cls = _plant_class(spec, _import(spec, module_name), class_name)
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
    except Exception as exc:  # noqa: BLE001 — the plugin's own bug, named as such
        raise PlantError(f"plant {spec!r}: {class_name}({_fmt(kwargs)}) raised "
                         f"{type(exc).__name__}: {exc}") from exc
    check_protocol(plant, what=f"plugin {spec}")
    if rate_hz is not None and abs(plant.info.rate_hz - rate_hz) > 1e-9 * rate_hz:
        raise ConfigError(f"plant {spec!r} runs at {plant.info.rate_hz} Hz and takes no rate_hz "
                          f"argument; drop --rate or give {class_name} a rate_hz parameter")
    return plant


def _import(spec: str, module_name: str):
    cwd = str(Path.cwd())
    if cwd not in sys.path and "" not in sys.path:
        sys.path.append(cwd)
    try:
        return importlib.import_module(module_name)
    except ImportError as exc:
        raise UnknownPlantError(f"plant {spec!r}: cannot import module {module_name!r} ({exc}); "
                                "is it on PYTHONPATH or in the current directory?") from exc
    except Exception as exc:  # noqa: BLE001 — a syntax error or a crash at import time
        raise PlantError(f"plant {spec!r}: importing {module_name!r} raised "
                         f"{type(exc).__name__}: {exc}") from exc


def _plant_class(spec: str, module, class_name: str) -> type:
    """``module.class_name`` if it is a class with every Plant method, else a refusal."""
    cls = getattr(module, class_name, None)
    if cls is None:
        raise UnknownPlantError(f"plant {spec!r}: module {module.__name__!r} has no class "
                                f"{class_name!r}")
    if not inspect.isclass(cls):
        raise ProtocolError(f"plant {spec!r}: {module.__name__}.{class_name} is a "
                            f"{type(cls).__name__}, not a class; a plugin names a Plant class "
                            "(docs/plants.md)")
    missing = [m for m in REQUIRED if not callable(getattr(cls, m, None))]
    if missing:
        raise ProtocolError(f"plant {spec!r}: {class_name} is not a Plant class: it has no "
                            f"method {', '.join(m + '()' for m in missing)}, so it was not "
                            f"constructed; a plant needs {', '.join(REQUIRED)} and an `info` "
                            "(docs/plants.md)")
    return cls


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
