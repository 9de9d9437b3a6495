"""Versioned datasets: immutable Parquet + manifest, built from session logs; training views.

`create` builds (or finds) a version; `DatasetVersion.open("NAME@vN")` reads one; `narx`,
`multistep` and `windows` turn a split into training arrays. docs/datasets.md has the layout.
The names resolve on first use (PEP 562), so `workbench.datasets.terms` — all a model's
runtime needs — is imported without polars.
"""

from __future__ import annotations

import importlib

_HOME = {"BuildResult": "build", "create": "build", "BuildConfig": "spec", "load_toml": "spec",
         "parse_segment": "spec", "parse_split": "spec", "DatasetNotFound": "store",
         "Store": "store", "VersionRef": "store", "DatasetVersion": "views", "Split": "views",
         "inverse_roles": "views", "multistep": "views", "narx": "views", "windows": "views",
         "lagged": "terms", "narx_terms": "terms"}

__all__ = sorted(_HOME)


def __getattr__(name: str):
    if name not in _HOME:
        raise AttributeError(f"module 'workbench.datasets' has no attribute {name!r}")
    return getattr(importlib.import_module(f"workbench.datasets.{_HOME[name]}"), name)
