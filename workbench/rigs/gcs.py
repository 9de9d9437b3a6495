"""A PI GCS 2.0 client over pyserial (E-709/E-727/E-753-class digital piezo controllers).

GCS is plain ASCII: one command per LF-terminated line; a query's answer is one or more lines,
each line of a multi-line answer but the last ending in space + LF; values come as
``axis=value``. Commands are not acknowledged, so after each one the client asks ``ERR?`` and
raises `GcsError` with PI's meaning of the code. Every read has a timeout (`LinkTimeout`); a
link that closes (unplugged, emulator killed) raises `DeviceLost`; an answer that does not parse
raises `GarbledAnswer`.
"""

from __future__ import annotations

import math
import re
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING
from urllib.parse import parse_qs

import serial

from workbench.errors import ConfigError, DeviceLost, GarbledAnswer, GcsError, LinkTimeout

if TYPE_CHECKING:  # numpy is imported only where a DRR? record is parsed
    import numpy as np

PREFIX = "gcs:"
BAUD_RANGE = (50, 10_000_000)
TIMEOUT_RANGE_S = (0.001, 60.0)
AXIS = re.compile(r"^[A-Za-z0-9_]{1,16}$")  # a GCS axis identifier: one token, no spaces
MAX_DIM = 64  # DRR? columns: a controller has a handful of record tables
MAX_LINES = 100_000  # of one answer: a DRR? of 5000 rows is the longest the client asks for
EXAMPLES = {"baud": "115200", "rate": "1000", "timeout": "0.5", "latency": "0.0012"}

# PI GCS error codes (PI's "GCS error codes" list; the subset a piezo controller raises here)
ERRORS = {
    0: "no error",
    1: "parameter syntax error",
    2: "unknown command",
    3: "command length out of limits or command buffer overrun",
    5: "unallowable move attempted on unreferenced axis, or move attempted with servo off",
    7: "position out of limits",
    8: "velocity out of limits",
    10: "controller was stopped by command",
    15: "invalid axis identifier",
    17: "parameter out of range",
    23: "invalid axis",
    54: "unknown parameter",
    73: "motion error: position error too large, servo switched off",
    301: "send buffer overflow",
    302: "voltage out of limits",
}


@dataclass(frozen=True)
class GcsSpec:
    """``gcs:PORT[?baud=115200&axis=1&rate=HZ&timeout=S&latency=S]``, validated before any
    port opens; ``latency_s`` is the reading latency the user declares (`workbench rig check`
    measures the stage's response delay), None when not given."""

    port: str
    baud: int = 115200
    axis: str = "1"
    rate_hz: float | None = None
    timeout_s: float = 0.5
    latency_s: float | None = None


def parse_spec(spec: str) -> GcsSpec:
    """Parse and check a rig spec; every refusal names the spec and the option."""
    target = spec[len(PREFIX):] if spec.startswith(PREFIX) else spec
    port, _, query = target.partition("?")
    if not port:
        raise ConfigError(f"plant {spec!r}: name the port, e.g. gcs:/dev/ttyUSB0?baud=115200")
    options = {k: v[-1] for k, v in parse_qs(query, keep_blank_values=True).items()}
    unknown = set(options) - {"baud", "axis", "rate", "timeout", "latency"}
    if unknown:
        raise ConfigError(f"plant {spec!r}: unknown option(s) {', '.join(sorted(unknown))}; "
                          "gcs: takes baud, axis, rate, timeout, latency")
    baud = _number(spec, "baud", options["baud"], int, BAUD_RANGE) if "baud" in options \
        else GcsSpec.baud
    rate = _number(spec, "rate", options["rate"], float, (1e-3, 1e6)) if "rate" in options \
        else None
    timeout = _number(spec, "timeout", options["timeout"], float, TIMEOUT_RANGE_S) \
        if "timeout" in options else GcsSpec.timeout_s
    latency = _number(spec, "latency", options["latency"], float, (0.0, 1.0)) \
        if "latency" in options else None
    axis = options.get("axis", GcsSpec.axis)
    if not AXIS.match(axis):
        raise ConfigError(f"plant {spec!r}: axis={axis!r} is not a GCS axis identifier "
                          "(letters, digits, '_'), e.g. axis=1")
    return GcsSpec(port, baud, axis, rate, timeout, latency)


def _number(spec: str, key: str, text: str, kind, bounds: tuple[float, float]):
    lo, hi = bounds
    try:
        value = kind(text)
    except ValueError:
        value = None
    if value is None or not math.isfinite(value) or not lo <= value <= hi:
        what = "an integer" if kind is int else "a number"
        raise ConfigError(f"plant {spec!r}: {key}={text!r} must be {what} in {lo:g}…{hi:g}, "
                          f"e.g. gcs:PORT?{key}={EXAMPLES[key]}")
    return value


class GcsClient:
    def __init__(self, port: str, *, baud: int = 115200, timeout_s: float = 0.5,
                 check_errors: bool = True):
        self.port_name, self.baud, self.timeout_s = port, baud, timeout_s
        self.check_errors = check_errors
        try:
            self.port = serial.serial_for_url(port, baudrate=baud, timeout=timeout_s,
                                              write_timeout=timeout_s)
        except (serial.SerialException, OSError) as exc:
            raise DeviceLost(f"cannot open {port}: {exc}; is the controller connected (or "
                             "`workbench rig emulate` running)?") from exc
        self.port.reset_input_buffer()

    # -- the byte level ------------------------------------------------------------------
    def _write(self, line: str) -> None:
        try:
            self.port.write((line + "\n").encode("ascii"))
        except (serial.SerialException, OSError) as exc:
            raise DeviceLost(f"{self.port_name}: the link went away while sending {line!r}: "
                             f"{exc}") from exc

    def _readline(self, command: str) -> str:
        try:
            raw = self.port.read_until(b"\n")
        except (serial.SerialException, OSError) as exc:
            raise DeviceLost(f"{self.port_name}: the link went away waiting for the answer "
                             f"to {command!r}: {exc}") from exc
        if not raw.endswith(b"\n"):
            if raw:
                raise GarbledAnswer(f"{self.port_name}: a partial line {raw!r} in answer to "
                                    f"{command!r} (no LF within {self.timeout_s:g} s)")
            raise LinkTimeout(f"{self.port_name}: no answer to {command!r} within "
                              f"{self.timeout_s:g} s")
        try:
            return raw.decode("ascii")
        except UnicodeDecodeError as exc:
            raise GarbledAnswer(f"{self.port_name}: non-ASCII bytes {raw!r} in answer to "
                                f"{command!r}") from exc

    # -- GCS -----------------------------------------------------------------------------
    def query(self, command: str) -> list[str]:
        """Send a query; the answer's lines (multi-line: every line but the last ends ' \\n')."""
        self._write(command)
        lines = []
        while len(lines) < MAX_LINES:
            line = self._readline(command)
            if line.endswith(" \n"):
                lines.append(line[:-2])
                continue
            lines.append(line[:-1])
            return lines
        raise GarbledAnswer(f"{self.port_name}: the answer to {command!r} goes on past "
                            f"{MAX_LINES} lines")

    def command(self, command: str) -> None:
        self._write(command)
        if self.check_errors:
            self.raise_error(command)

    def error(self) -> int:
        answer = self.query("ERR?")[0].strip()
        try:
            return int(answer)
        except ValueError as exc:
            raise GarbledAnswer(f"{self.port_name}: ERR? answered {answer!r}") from exc

    def raise_error(self, command: str) -> None:
        code = self.error()
        if code:
            raise GcsError(code, ERRORS.get(code, "see PI's GCS error list"), command)

    def values(self, command: str, axis: str = "1") -> float:
        """``POS? 1`` → the float after ``1=``."""
        line = self.query(f"{command} {axis}")[0]
        key, sep, value = line.partition("=")
        if not sep or key.strip() != axis:
            raise GarbledAnswer(f"{self.port_name}: {command} {axis} answered {line!r}, "
                                f"expected '{axis}=value'")
        return finite(value, f"{self.port_name}: {command} {axis} answered {line!r}")

    def upload_wave(self, table: int, points, *, per_line: int = 64) -> None:
        """``WAV t X PNT 1 n v…`` then ``WAV t & PNT start n v…`` (lines of ``per_line``)."""
        points = [float(p) for p in points]
        for i in range(0, len(points), per_line):
            chunk = points[i:i + per_line]
            mode = "X" if i == 0 else "&"
            self.command(f"WAV {table} {mode} PNT {i + 1} {len(chunk)} "
                         + " ".join(f"{v:.6f}" for v in chunk))

    def read_record(self, tables: list[int], count: int, *, per_query: int = 5000):
        """``DRR?`` in pieces: (sample time [s], array (count, len(tables)))."""
        import numpy as np

        parts, sample_time = [], None
        for start in range(1, count + 1, per_query):
            n = min(per_query, count - start + 1)
            header, rows = parse_record(self.query(f"DRR? {start} {n} "
                                                   + " ".join(map(str, tables))))
            if rows.shape[1] != len(tables):
                raise GarbledAnswer(f"{self.port_name}: DRR? answered {rows.shape[1]} columns "
                                    f"for {len(tables)} record tables")
            sample_time = finite(header.get("SAMPLE_TIME", ""), f"{self.port_name}: DRR? "
                                 "header's SAMPLE_TIME", positive=True)
            parts.append(rows)
        return sample_time, (np.concatenate(parts) if parts else np.empty((0, len(tables))))

    def servo_time_s(self, axis: str = "1") -> float:
        """The servo update time (parameter 0x0E000200 of E-7xx controllers)."""
        line = self.query(f"SPA? {axis} 0x0E000200")[0]
        return finite(line.partition("=")[2], f"{self.port_name}: SPA? answered {line!r}",
                      positive=True)

    def identify(self) -> str:
        return self.query("*IDN?")[0].strip()

    def round_trip_s(self, command: str = "POS? 1") -> float:
        t0 = time.perf_counter()
        self.query(command)
        return time.perf_counter() - t0

    def close(self) -> None:
        try:
            self.port.close()
        except (serial.SerialException, OSError):
            pass


def finite(text: str, what: str, *, positive: bool = False) -> float:
    """``text`` as a finite float (positive if asked), else `GarbledAnswer` saying ``what``."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not math.isfinite(value) or (positive and value <= 0):
        raise GarbledAnswer(f"{what}: {text.strip()!r} is not a "
                            f"{'positive ' if positive else ''}finite number")
    return value


def parse_record(lines: list[str]) -> tuple[dict[str, str], np.ndarray]:
    """A ``DRR?`` answer: the ``# KEY = VALUE`` header up to ``# END_HEADER``, then rows of
    space-separated values -> (header, array (rows, DIM)). Anything else is `GarbledAnswer`."""
    import numpy as np

    header: dict[str, str] = {}
    for i, line in enumerate(lines):
        if not line.startswith("#"):
            raise GarbledAnswer(f"DRR? answer without END_HEADER (line {i + 1}: {line!r})")
        key, _, value = line[1:].partition("=")
        if key.strip() == "END_HEADER":
            body = lines[i + 1:]
            break
        header[key.strip()] = value.strip()
    else:
        raise GarbledAnswer("DRR? answer without END_HEADER")
    text = header.get("DIM", "1")
    dim = int(text) if re.fullmatch(r"[0-9]{1,3}", text) else 0
    if not 1 <= dim <= MAX_DIM:
        raise GarbledAnswer(f"DRR? answer: DIM = {text!r} is not a column count in 1…{MAX_DIM}")
    if not body:
        return header, np.empty((0, dim))
    try:
        values = np.array(" ".join(body).split(), dtype=np.float64)
    except ValueError:
        raise GarbledAnswer("DRR? answer: a row holds something that is not a number") from None
    if not np.all(np.isfinite(values)):
        raise GarbledAnswer("DRR? answer: a value is not finite")
    if values.size % dim:
        raise GarbledAnswer(f"DRR? answer: {values.size} values do not fill rows of {dim}")
    return header, values.reshape(-1, dim)
