"""Session logs: MCAP files with blocks of samples and a session metadata record."""

from workbench.logs.reader import RecoveredLogWarning, SessionLog, read_log
from workbench.logs.writer import SessionWriter, prepare_output

__all__ = ["SessionWriter", "SessionLog", "RecoveredLogWarning", "read_log", "prepare_output"]
