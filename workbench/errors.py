"""One exception tree for everything the workbench refuses.

Every leaf also subclasses the builtin a Python caller would expect (``ValueError``,
``FileExistsError`` …), so library users can catch either. The CLI prints ``str(error)`` as one
line and exits non-zero; messages therefore say what was wrong *and* what to do.
"""


class WorkbenchError(Exception):
    """Root of every error the workbench raises on purpose."""


class ConfigError(WorkbenchError, ValueError):
    """A parameter, option or config file is invalid."""


class LimitError(ConfigError):
    """A requested signal or setting lies outside a plant's limits."""


class PlantError(WorkbenchError, RuntimeError):
    """A plant could not be built, or refused a command."""


class UnknownPlantError(PlantError, LookupError):
    """A plant spec names no preset, plugin or rig."""


class ProtocolError(PlantError, TypeError):
    """A (plugin) plant does not satisfy the Plant protocol."""


class LogFormatError(WorkbenchError, ValueError):
    """A file is not a readable workbench session log."""


class OutputExistsError(WorkbenchError, FileExistsError):
    """Refusing to overwrite an existing output without --force."""


class OutputPathError(WorkbenchError, OSError):
    """An output path cannot be written."""


class InterruptedRun(WorkbenchError, KeyboardInterrupt):
    """A run stopped by Ctrl-C or SIGTERM after its outputs were closed cleanly."""
