"""Session logs: MCAP files with blocks of samples and a session metadata record."""

from workbench.logs.reader import RecoveredLogWarning, SessionLog, log_columns, read_log
from workbench.logs.writer import SessionWriter, prepare_output

__all__ = ["SessionWriter", "SessionLog", "RecoveredLogWarning", "log_columns", "read_log",
           "prepare_output"]
