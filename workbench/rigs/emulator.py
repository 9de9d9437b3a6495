"""A GCS 2.0 device on a pseudo-terminal, backed by any plant: ``workbench rig emulate``.

It serves the command subset the client uses, with one axis ``1``, and advances its plant in
wall-clock time at the plant's own servo rate: every command first brings the simulation up to
now, holding the output voltage set last (open loop, ``SVO 1 0``), or closing a PI loop on the
position at the servo rate (``SVO 1 1``, ``MOV``). Bytes take the time the configured baud rate
gives them, in both directions, so a client meets the latency a real RS-232 link has.

While the link is quiet a ticker thread keeps the simulation up to date (every 2 ms), as a
real device runs whether asked or not. Without it a plugin plant stepped in Python (the
`duhem_stage` example: 0.14 ms of CPU per 1 kHz step, 0.8 ms on a loaded machine) caught up
on the whole idle time inside the first command after a pause — 8 s of silence became 1–6 s
of simulation before ``*IDN?`` was answered, past the client's timeout. A plant the machine
cannot simulate in real time (that plugin on a loaded machine) would still fall ever further
behind: the emulator then lets the simulated clock slip — never more than `MAX_BEHIND_S`
behind the wall clock, the excess skipped as if the device had paused — and says so on its
console, so that it keeps answering; a record taken while it slips is not a real-time one.
"""

from __future__ import annotations

import math
import os
import sys
import threading
import time
import tty
from pathlib import Path

import numpy as np

from workbench.errors import ConfigError
from workbench.rigs.gcs import ERRORS

IDN = "(c)2026 workbench GCS emulator, E-7xx emulated ({plant}), 0000000000, 1.0.0"
BITS_PER_BYTE = 10  # start + 8 data + stop
MAX_BEHIND_S = 0.05  # the simulated clock slips rather than fall further behind the wall clock


class Device:
    """The GCS state machine around a plant; `handle` takes one line, returns the answer."""

    def __init__(self, plant, *, name: str):
        self.plant, self.name = plant, name
        info = plant.info
        self.rate = info.rate_hz
        self.lo, self.hi = info.command_min_v, info.command_max_v
        self.reset()
        block = plant.simulate(np.linspace(self.lo, self.hi, round(0.2 * self.rate)))
        y = block["displacement"]
        self.travel = (float(y.min()), float(y.max()))  # TMN?/TMX?: what full range reaches
        self.reset()
        gain = (self.travel[1] - self.travel[0]) / (self.hi - self.lo)
        # the device's own servo (SVO 1 1): a PI of ~100 Hz bandwidth, as a stage ships tuned
        self.kp, self.ki = 0.2 / gain, 2 * math.pi * 100 / gain
        self.integral = 0.0

    def reset(self) -> None:
        s = self.plant.reset(0)
        self.u, self.y = s.command_v, s.displacement_um
        self.t0 = time.perf_counter()
        self.k = 0
        self.slipped_s = 0.0
        self.servo = False
        self.target = self.y
        self.error = 0
        self.tables: dict[int, list[float]] = {}  # wave tables (open-loop volts)
        self.wsl = 1  # wave table connected to generator 1
        self.cycles = 1  # WGC
        self.wtr = 1  # WTR: each wave point lasts this many servo cycles
        self.wave = None  # (start servo cycle, commands at the servo rate) while running
        self.record_options = {1: 2, 2: 16}  # DRC: table -> option (2 position, 16 voltage)
        self.rtr = 1  # RTR: record every n servo cycles
        self.recorded = {2: [], 16: []}
        self.trigger = (0, "0")  # DRT: recording starts with the wave generator

    def advance(self) -> None:
        due = int((time.perf_counter() - self.t0) * self.rate)
        n = due - self.k
        if n <= 0:
            return
        most = max(1, round(MAX_BEHIND_S * self.rate))
        if n > most:  # cannot keep up: skip the excess (see the module docstring)
            self.slipped_s += (n - most) / self.rate
            self.t0 += (n - most) / self.rate
            due, n = self.k + most, most
        if self.wave is not None and not self.servo:
            self._play(n)
        elif self.servo:
            for _ in range(n):
                e = self.target - self.y
                raw = self.integral + self.kp * e
                self.u = min(self.hi, max(self.lo, raw))
                if self.u == raw:  # conditional integration: no windup at the limits
                    self.integral += self.ki * e / self.rate
                self.y = self.plant.step(self.u).displacement_um
        else:
            block = self.plant.simulate(np.full(n, self.u))
            self.y = float(block["displacement"][-1])
        self.k = due

    def _play(self, n: int) -> None:
        """The wave generator: the next n servo cycles of the wave (then hold its last value),
        simulated in one batch and recorded every RTR cycles."""
        start, wave = self.wave
        i0 = self.k - start
        idx = np.arange(i0, i0 + n)
        u = np.where(idx < wave.size, wave[np.minimum(idx, wave.size - 1)], wave[-1])
        block = self.plant.simulate(u)
        keep = (idx % self.rtr == 0) & (idx < wave.size)
        self.recorded[2].extend(block["displacement"][keep].tolist())
        self.recorded[16].extend(block["command"][keep].tolist())
        self.u, self.y = float(u[-1]), float(block["displacement"][-1])
        if i0 + n >= wave.size:
            self.wave = None

    def handle(self, line: str) -> str | None:
        self.advance()
        parts = line.strip().split()
        if not parts:
            return None
        cmd, args = parts[0].upper(), parts[1:]
        try:
            return self._dispatch(cmd, args)
        except (ValueError, IndexError):
            self.error = self.error or 1
            return None

    def _axis_value(self, args) -> tuple[str, float]:
        if len(args) != 2:
            raise ValueError
        if args[0] != "1":
            self.error = 15
            raise LookupError
        return args[0], float(args[1])

    def _dispatch(self, cmd: str, args: list[str]) -> str | None:
        f = "{:.6f}".format
        queries = {
            "*IDN?": lambda: IDN.format(plant=self.name),
            "ERR?": self._take_error, "CSV?": lambda: "2.0", "SAI?": lambda: "1",
            "SVO?": lambda: f"1={int(self.servo)}", "SVA?": lambda: f"1={f(self.u)}",
            "VOL?": lambda: f"1={f(self.u)}", "POS?": lambda: f"1={f(self.y)}",
            "MOV?": lambda: f"1={f(self.target)}",
            "ONT?": lambda: f"1={int(self.servo and abs(self.y - self.target) < 0.01)}",
            "TMN?": lambda: f"1={f(self.travel[0])}", "TMX?": lambda: f"1={f(self.travel[1])}",
            "VMI?": lambda: f"1={f(self.lo)}", "VMA?": lambda: f"1={f(self.hi)}",
            "HLP?": self._help,
            "WGO?": lambda: f"1={int(self.wave is not None)}",
            "RTR?": lambda: str(self.rtr),
            "DRT?": lambda: f"1={self.trigger[0]}",
            "SPA?": lambda: f"1 0x0E000200={1.0 / self.rate:.9f}",  # servo update time [s]
        }
        if cmd == "DRR?":
            return self._record(args)
        if cmd in queries:
            if cmd not in ("*IDN?", "ERR?", "CSV?", "SAI?", "HLP?", "RTR?", "SPA?", "DRT?") \
                    and args \
                    and args != ["1"]:
                self.error = 15
                return None
            return queries[cmd]()
        try:
            if cmd == "SVO":
                _, v = self._axis_value(args)
                self.servo = v != 0
                if self.servo:  # bumpless: hold where it is
                    self.target, self.integral = self.y, self.u
            elif cmd == "SVA":
                _, v = self._axis_value(args)
                if self.servo:
                    self.error = 5
                elif not self.lo <= v <= self.hi:
                    self.error = 302
                else:
                    self.u = v
            elif cmd == "MOV":
                _, v = self._axis_value(args)
                if not self.servo:
                    self.error = 5
                elif not self.travel[0] <= v <= self.travel[1]:
                    self.error = 7
                else:
                    self.target = v
            elif cmd == "WAV":
                self._wav(args)
            elif cmd == "WSL":
                self.wsl = int(args[1])
            elif cmd == "WGC":
                self.cycles = max(1, int(args[1]))
            elif cmd == "WTR":  # WTR 0 n 0: every wave point lasts n servo cycles
                self.wtr = max(1, int(args[1]))
            elif cmd == "DRC":
                self.record_options[int(args[0])] = int(args[2])
            elif cmd == "RTR":
                self.rtr = max(1, int(args[0]))
            elif cmd == "DRT":  # DRT table source value; only the default (0: WGO starts it)
                if int(args[1]) != 0:
                    self.error = 17
                else:
                    self.trigger = (0, args[2] if len(args) > 2 else "0")
            elif cmd == "WGO":
                self._wgo(int(args[1]))
            else:
                self.error = 2
        except LookupError:
            pass
        return None

    def _wav(self, args: list[str]) -> None:
        """WAV t X|& PNT start n v1 … vn; WAV t X|& SIN_P seg amp offset len start center;
        WAV t X|& LIN seg amp offset len start speedupdown (X starts anew, & appends)."""
        table, mode, kind = int(args[0]), args[1], args[2].upper()
        if kind == "PNT":
            n = int(args[4])
            values = [float(v) for v in args[5:5 + n]]
            if len(values) != n:
                self.error = 1
                return
        elif kind in ("SIN_P", "LIN"):
            values = segment(kind, *[float(a) for a in args[3:9]])
        else:
            self.error = 54
            return
        if any(not self.lo <= v <= self.hi for v in values):
            self.error = 302
            return
        if mode == "X" or table not in self.tables:
            self.tables[table] = []
        self.tables[table].extend(values)

    def _wgo(self, mode: int) -> None:
        if mode == 0:
            self.wave = None
            return
        points = self.tables.get(self.wsl)
        if not points:
            self.error = 17
            return
        wave = np.repeat(np.asarray(points * self.cycles, dtype=np.float64), self.wtr)
        self.recorded = {2: [], 16: []}
        self.wave = (self.k, wave)

    def _record(self, args: list[str]) -> str:
        """DRR? start n table…: the GCS data header, then one line per sample."""
        start, n = int(args[0]), int(args[1])
        tables = [int(t) for t in args[2:]] or [1]
        cols = [self.recorded[self.record_options.get(t, 2)] for t in tables]
        have = min(len(c) for c in cols)
        rows = range(start - 1, min(start - 1 + n, have))
        header = ["# TYPE = 1", "# SEPARATOR = 32", f"# DIM = {len(tables)}",
                  f"# SAMPLE_TIME = {self.rtr / self.rate:.9f}", f"# NDATA = {len(rows)}",
                  "# END_HEADER"]
        body = [" ".join(f"{c[i]:.6f}" for c in cols) for i in rows]
        return " \n".join(header + body)

    def _take_error(self) -> str:
        code, self.error = self.error, 0
        return str(code)

    def _help(self) -> str:
        lines = ["The following commands are available:", "*IDN? ERR? CSV? SAI? HLP?",
                 "SVO SVO? SVA SVA? VOL? POS? MOV MOV? ONT? TMN? TMX? VMI? VMA?",
                 "WAV WSL WGC WTR WGO WGO? DRC DRT DRT? RTR RTR? DRR? SPA?",
                 "end of help"]
        return " \n".join(lines)


def segment(kind: str, seg: float, amp: float, offset: float, length: float, start: float,
            shape: float) -> list[float]:
    """A wave segment of ``seg`` points, the curve ``length`` points long from ``start``.

    SIN_P: one period of offset + amp·(1 − cos)/2 — from the offset up to offset + amp and
    back, its maximum at ``shape`` (the curve centre point; default length/2 when 0);
    LIN: a ramp from offset to offset + amp, its ends smoothed over ``shape`` points (speed-up
    and slow-down). Our reading of PI's segment definitions; check against your manual."""
    n, L, s0 = int(seg), max(int(length), 1), int(start)
    j = np.arange(n) - s0
    inside = (j >= 0) & (j < L)
    x = np.clip(j, 0, L) / L
    if kind == "SIN_P":
        center = (shape / L) if shape > 0 else 0.5
        phase = np.where(x <= center, x / (2 * center), 0.5 + (x - center) / (2 * (1 - center)))
        v = np.where(inside, offset + amp * (1 - np.cos(2 * np.pi * phase)) / 2, offset)
    else:
        r = int(shape)
        ramp = x.copy()
        if r > 0:  # cosine speed-up/slow-down at both ends of the ramp
            ramp = np.interp(np.arange(n) - s0, [0, r, L - r, L],
                             [0, r / (2 * L), 1 - r / (2 * L), 1]) if 2 * r < L else x
        v = np.where(j < 0, offset, offset + amp * np.where(inside, ramp, 1.0))
    return [float(a) for a in v]


class PtyServer:
    """Serve a `Device` on a new pseudo-terminal; ``link`` becomes a symlink to its tty."""

    TICK_S = 0.002

    def __init__(self, device: Device, *, baud: int = 115200, link: Path | None = None):
        self.device, self.baud = device, baud
        self.lock = threading.Lock()
        self._open = True
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)  # no echo, no CR/LF translation: bytes as a UART passes them
        self.tty = os.ttyname(self.slave)
        self.link = link
        if link is not None:
            link = Path(link)
            if link.is_symlink():  # a stale link of an earlier emulator
                link.unlink()
            elif link.exists():
                raise ConfigError(f"--link {link}: exists and is not a symlink; the emulator "
                                  "replaces only its own stale links — choose another path")
            link.parent.mkdir(parents=True, exist_ok=True)
            link.symlink_to(self.tty)

    def _wire(self, n: int) -> None:
        time.sleep(n * BITS_PER_BYTE / self.baud)

    def _tick(self) -> None:
        """Keep the simulation up to date while no command arrives; report a slipping clock."""
        told = 0.0
        while self._open:
            with self.lock:
                self.device.advance()
                slipped = self.device.slipped_s
            if slipped - told >= max(0.1, told):  # at each doubling: a note, not a flood
                print(f"warning: the emulator is {slipped:.2f} s behind real time in all: the "
                      "plant simulates slower than the wall clock on this machine (its clock "
                      "slips; records taken now are not real-time)", file=sys.stderr, flush=True)
                told = slipped
            time.sleep(self.TICK_S)

    def serve_forever(self) -> None:
        buf = b""
        threading.Thread(target=self._tick, daemon=True).start()
        try:
            while True:
                chunk = os.read(self.master, 4096)
                if not chunk:
                    continue
                buf += chunk
                while b"\n" in buf:
                    line, buf = buf.split(b"\n", 1)
                    self._wire(len(line) + 1)  # the command's own time on the wire
                    with self.lock:
                        answer = self.device.handle(line.decode("ascii", errors="replace"))
                    if answer is not None:  # streamed as a UART would: 1 KiB at a time
                        data = (answer + "\n").encode("ascii")
                        for i in range(0, len(data), 1024):
                            piece = data[i:i + 1024]
                            self._wire(len(piece))
                            os.write(self.master, piece)
        finally:
            self.close()

    def close(self) -> None:
        self._open = False
        for fd in (self.master, self.slave):
            try:
                os.close(fd)
            except OSError:
                pass
        if self.link is not None and Path(self.link).is_symlink():
            Path(self.link).unlink()


assert set(ERRORS) >= {2, 5, 7, 15, 302}
