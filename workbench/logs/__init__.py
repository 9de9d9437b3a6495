"""Session logs: MCAP files with protobuf blocks of samples and a session metadata record."""

from workbench.logs.output import partial_path, prepare_output
from workbench.logs.reader import RecoveredLogWarning, SessionLog, log_columns, read_log
from workbench.logs.writer import PartialLogWarning, SessionWriter

__all__ = ["SessionWriter", "SessionLog", "RecoveredLogWarning", "PartialLogWarning",
           "log_columns", "read_log", "prepare_output", "partial_path"]
