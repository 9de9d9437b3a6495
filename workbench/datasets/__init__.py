"""Versioned datasets: immutable Parquet + manifest, built from session logs; training views.

`create` builds (or finds) a version; `DatasetVersion.open("NAME@vN")` reads one; `narx`,
`multistep` and `windows` turn a split into training arrays. docs/datasets.md has the layout.
"""

from workbench.datasets.build import BuildResult, create
from workbench.datasets.spec import BuildConfig, load_toml, parse_segment, parse_split
from workbench.datasets.store import DatasetNotFound, Store, VersionRef
from workbench.datasets.views import (DatasetVersion, Split, inverse_roles, lagged, multistep,
                                      narx, narx_terms, windows)

__all__ = ["BuildConfig", "BuildResult", "DatasetNotFound", "DatasetVersion", "Split", "Store",
           "VersionRef", "create", "inverse_roles", "lagged", "load_toml", "multistep", "narx",
           "narx_terms", "parse_segment", "parse_split", "windows"]
