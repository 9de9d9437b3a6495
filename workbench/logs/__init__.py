"""Session logs: MCAP files with protobuf blocks of samples and a session metadata record.

The names resolve on first use (PEP 562): a trial that only writes its log never imports
the reader, and with it polars (0.3 s of a command-line trial's start-up).
"""

from __future__ import annotations

import importlib

_HOME = {"SessionWriter": "writer", "PartialLogWarning": "writer", "SessionLog": "reader",
         "RecoveredLogWarning": "reader", "log_columns": "reader", "read_log": "reader",
         "prepare_output": "output", "partial_path": "output"}

__all__ = ["SessionWriter", "SessionLog", "RecoveredLogWarning", "PartialLogWarning",
           "log_columns", "read_log", "prepare_output", "partial_path"]


def __getattr__(name: str):
    if name not in _HOME:
        raise AttributeError(f"module 'workbench.logs' has no attribute {name!r}")
    return getattr(importlib.import_module(f"workbench.logs.{_HOME[name]}"), name)
