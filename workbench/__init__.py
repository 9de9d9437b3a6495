"""workbench: identify and control piezoelectric actuators.

Data flows one way: plant + excitation -> session log (MCAP) -> dataset version -> model ->
controller trial / replay -> session log again. See DESIGN notes in the README.

The public Python API (docs/api.md) is re-exported here, each function the same stage its
command-line verb calls (`workbench.api`)::

    import workbench as wb
    wb.acquire("runs/a.mcap", plant="p753", excitation="multisine", duration_s=2, seed=1)
    wb.create_dataset("io", ["runs/a.mcap"])
    wb.train("narmax", "io", "models/n", hidden=4, max_iter=10)
    model = wb.load_model("models/n")          # numpy only: no torch for a NARMAX

and the scikit-learn estimators (`workbench.estimators`): ``wb.NarmaxRegressor``,
``wb.ArxRegressor``. Every name resolves on first use (PEP 562), so ``import workbench`` costs
only this file: no numba, polars, torch or rerun until a function needs them.
"""

from __future__ import annotations

import importlib

__version__ = "0.1.0"

# public name -> the module that defines it (imported on first access)
_LAZY = {name: "workbench.api" for name in (
    "acquire", "read_log", "create_dataset", "open_dataset", "train", "load_model", "evaluate",
    "trial", "replay", "compare", "Workspace", "WorkbenchError")}
_LAZY |= {"NarmaxRegressor": "workbench.estimators", "ArxRegressor": "workbench.estimators"}

__all__ = ["__version__", *_LAZY]


def __getattr__(name: str) -> object:
    module = _LAZY.get(name)
    if module is None:  # a subpackage (workbench.datasets …) is found by the import system
        raise AttributeError(f"module 'workbench' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # the next access is a plain attribute
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
