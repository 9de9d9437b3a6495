"""One exception tree for everything the workbench refuses.

Every leaf also subclasses the builtin a Python caller would expect (``ValueError``,
``FileExistsError`` …), so library users can catch either. The CLI prints ``str(error)`` as one
line and exits non-zero; messages therefore say what was wrong *and* what to do.

Each class carries the exit code the command line returns for it (docs/security.md):

====  =====================================================================================
0     success
1     a runtime failure: a device that vanished, a file that cannot be written, a failed
      build, a bug (`EXIT_FAILURE`)
2     a usage or validation error: a bad option, value or input file (`EXIT_USAGE`)
3     a trial that diverged or failed (`EXIT_TRIAL`)
130   interrupted by Ctrl-C or SIGTERM, outputs closed cleanly (`EXIT_INTERRUPTED`)
====  =====================================================================================
"""

EXIT_OK, EXIT_FAILURE, EXIT_USAGE, EXIT_TRIAL, EXIT_INTERRUPTED = 0, 1, 2, 3, 130


class WorkbenchError(Exception):
    """Root of every error the workbench raises on purpose."""

    exit_code = EXIT_FAILURE  # a runtime failure unless a subclass says otherwise


class ConfigError(WorkbenchError, ValueError):
    """A parameter, option or config file is invalid."""

    exit_code = EXIT_USAGE


class LimitError(ConfigError):
    """A requested signal or setting lies outside a plant's limits."""


class PlantError(WorkbenchError, RuntimeError):
    """A plant could not be built, or refused a command."""


class UnknownPlantError(PlantError, LookupError):
    """A plant spec names no preset, plugin or rig."""

    exit_code = EXIT_USAGE


class ProtocolError(PlantError, TypeError):
    """A (plugin) plant does not satisfy the Plant protocol."""

    exit_code = EXIT_USAGE


class LogFormatError(WorkbenchError, ValueError):
    """A file is not a readable workbench session log."""

    exit_code = EXIT_USAGE


class OutputExistsError(WorkbenchError, FileExistsError):
    """Refusing to overwrite an existing output without --force."""

    exit_code = EXIT_USAGE


class OutputPathError(WorkbenchError, OSError):
    """An output path cannot be written."""


class RigError(PlantError):
    """A real device (or its emulator) failed or refused something."""


class LinkTimeout(RigError, TimeoutError):
    """The device did not answer within the read timeout."""


class DeviceLost(RigError, ConnectionError):
    """The serial link went away (unplugged, powered off, emulator killed)."""


class GarbledAnswer(RigError):
    """The device answered something that is not a GCS answer to the command sent."""


class GcsError(RigError):
    """The controller reported an error code after a command (``ERR?``)."""

    def __init__(self, code: int, meaning: str, command: str):
        self.code, self.meaning, self.command = code, meaning, command
        super().__init__(f"the controller rejected {command!r}: error {code} ({meaning})")
