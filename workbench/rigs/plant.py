"""A GCS controller as a Plant: ``--plant gcs:/dev/ttyUSB0[?baud=115200&axis=1&rate=HZ]``.

Host-paced: each step sets the open-loop voltage (``SVA``) at once, waits for the period's
tick of the control clock, then reads the position (``POS?``): the reading measures the stage
under the command held over the whole period, as the log's convention says (u(k) held over
period k, y(k) at its end). Sending ``SVA`` and ``POS?`` back to back at the tick instead
read the stage a few milliseconds after the new command — at 100 Hz behind the emulated
`duhem_stage` the readings correlated 0.44 with u(k) and 0.75 with u(k−1), a mixture no model
identifies (2.7 µm free run against 13 nm simulated). The reading is taken when the device
parses ``POS?``, the query's wire time after the tick (0.6 ms at 115200 baud), and is
available one answer later; the next command leaves right after it. A host that falls behind
its clock (counted in ``late``) still holds each command half a period before reading it. The
default rate is the largest of
a few round numbers that leaves 40 % margin over what the baud rate can carry for one step
(a fixed number, so models identified on one session fit the next); every step's round trip
is logged (``round_trip_us``) and late ticks are counted. Limits come from the device
(``VMI?``/``VMA?``, ``TMN?``/``TMX?``) and every command is clamped to them before it is sent.
Closing sets the rest voltage while the link is up.
"""

from __future__ import annotations

import math
import sys
import time

from workbench.errors import ConfigError, RigError
from workbench.plants.protocol import PlantInfo, Sample, SteppedPlant, check_command
from workbench.rigs.gcs import PREFIX, GcsClient, parse_spec
from workbench.signals import Channel, Role

ROUND_TRIP = Channel("round_trip_us", "us", Role.STATE,
                     "host-paced step: POS? sent at the tick to its answer, wall clock")
STEP_BYTES = 40  # "SVA 1 xx.xxxxxx\n" + "POS? 1\n" + "1=xx.xxxxxx\n", with room
RATES = (5000, 2000, 1000, 500, 250, 200, 100, 50, 20, 10)


def default_rate(baud: int) -> float:
    return float(next((r for r in RATES if r <= 0.6 * link_rate(baud)), RATES[-1]))


def link_rate(baud: int) -> float:
    """Host-paced steps per second the wire carries at ``baud`` (10 bits a byte)."""
    return baud / 10 / STEP_BYTES


class GcsPlant(SteppedPlant):
    def __init__(self, spec: str, *, rate_hz: float | None = None):
        parsed = parse_spec(spec)  # every option checked before the port is opened
        port, baud = parsed.port, parsed.baud
        rate = rate_hz or parsed.rate_hz or default_rate(baud)
        if rate > link_rate(baud):
            raise ConfigError(f"plant {spec!r}: {rate:g} Hz host-paced is more steps than "
                              f"{baud} baud carries ({link_rate(baud):.0f} per second); lower "
                              "--rate, raise ?baud=, or use --device-paced")
        self.spec, self.axis = spec, parsed.axis
        self.client = GcsClient(port, baud=baud, timeout_s=parsed.timeout_s)
        c = self.client
        self.identity = c.identify()
        axes = c.query("SAI?")
        if self.axis not in [a.strip() for a in axes]:
            raise RigError(f"{port}: no axis {self.axis!r} (the controller has "
                           f"{', '.join(a.strip() for a in axes)}); pass ?axis=…")
        lo, hi = c.values("VMI?", self.axis), c.values("VMA?", self.axis)
        self.travel = (c.values("TMN?", self.axis), c.values("TMX?", self.axis))
        c.command(f"SVO {self.axis} 0")  # open loop: the workbench is the controller
        self.info = PlantInfo(kind="gcs", name=spec, rate_hz=rate, command_min_v=lo,
                              command_max_v=hi, rest_v=min(max(0.0, lo), hi), simulated=False,
                              channels=(ROUND_TRIP,),
                              parameters={"identity": self.identity, "port": port,
                                          "baud": baud, "axis": self.axis,
                                          "travel_um": list(self.travel), "paced": "host"},
                              latency_s=parsed.latency_s)
        self.late = self.steps = 0  # over the plant's life (a trial's check, then its run)
        self._up = True

    def _clamp(self, u: float) -> float:
        return min(self.info.command_max_v, max(self.info.command_min_v, check_command(u)))

    def reset(self, seed: int | None = None) -> Sample:
        """Rest voltage, a settling pause, then the clock starts (seed: a real stage has none)."""
        c = self.client
        c.command(f"SVA {self.axis} {self.info.rest_v:.6f}")
        time.sleep(0.05)
        y = c.values("POS?", self.axis)
        self.k = 0
        self.t0 = time.perf_counter()
        return Sample(0, self.info.rest_v, y, {ROUND_TRIP.name: 0.0})

    def step(self, command_v: float) -> Sample:
        """Send u(k) now, wait for the end of period k, read y(k) (see the module docstring)."""
        u = self._clamp(command_v)
        self.k += 1
        self.steps += 1
        self.client._write(f"SVA {self.axis} {u:.6f}")  # not ERR?-checked: one trip per step
        sent, period = time.perf_counter(), 1.0 / self.info.rate_hz
        wait = self.t0 + self.k * period - sent
        if wait < -period:
            self.late += 1
        # a late host still lets the stage take the command before reading it: at least half a
        # period (reading at once would mix u(k) and u(k − 1) again)
        time.sleep(max(wait, 0.5 * period))
        t0 = time.perf_counter()
        y = self.client.values("POS?", self.axis)
        rtt = (time.perf_counter() - t0) * 1e6
        return Sample(self.k * self.info.period_ns, u, y, {ROUND_TRIP.name: rtt})

    def response_delay_s(self, *, steps: int = 6, window_s: float = 0.03) -> dict:
        """How long the stage's reading takes to show a command: ``steps`` small voltage steps
        (1 % of the range, alternately up and down from the present voltage, open loop), each
        followed by back-to-back ``POS?`` for ``window_s``; the delay is from the ``SVA``'s
        arrival (sent + its wire time) to the first reading past half the step's final change
        as the device parsed it (sent + the query's wire time). Resolution: one round trip,
        dithered by a random pause before each step. Leaves the stage at the voltage it found."""
        import random

        c, ax = self.client, self.axis
        u0 = c.values("SVA?", ax)
        span = self.info.command_max_v - self.info.command_min_v
        du = 0.01 * span * (1 if u0 + 0.01 * span <= self.info.command_max_v else -1)
        bits = 10 / c.baud
        delays = []
        for i in range(steps):
            target = u0 + du if i % 2 == 0 else u0
            before = c.values("POS?", ax)
            time.sleep(random.uniform(0.0, 0.003))
            sent = time.perf_counter()
            c._write(f"SVA {ax} {target:.6f}")
            landed = sent + len(f"SVA {ax} {target:.6f}\n") * bits
            polls = []
            while time.perf_counter() - sent < window_s:
                t = time.perf_counter() + len(f"POS? {ax}\n") * bits
                polls.append((t, c.values("POS?", ax)))
            final = polls[-1][1]
            half = before + (final - before) / 2
            moved = [t for t, y in polls if (y - half) * (final - before) > 0]
            if moved and abs(final - before) > 0:
                delays.append(moved[0] - landed)
        c.command(f"SVA {ax} {u0:.6f}")
        if not delays:
            return {"steps": steps, "delay_s": None}
        return {"steps": steps, "delay_s": float(sorted(delays)[len(delays) // 2]),
                "spread_s": float(max(delays) - min(delays)), "step_v": abs(du)}

    # -- device-paced: the controller's wave generator and data recorder ---------------------
    def servo_rate_hz(self) -> float:
        return 1.0 / self.client.servo_time_s(self.axis)

    def record_wave(self, commands, *, divisor: int, progress=None):
        """Play ``commands`` (volts, one per ``divisor`` servo cycles) on the wave generator,
        record position and output voltage at the same rate, and download the record.
        Returns a Block at servo rate / ``divisor``."""
        import numpy as np

        from workbench.plants.protocol import check_commands

        u = np.clip(check_commands(commands), self.info.command_min_v, self.info.command_max_v)
        c, ax = self.client, self.axis
        c.command(f"SVO {ax} 0")
        c.upload_wave(1, u)
        for cmd in (f"WSL {ax} 1", f"WGC {ax} 1", f"WTR 0 {divisor} 0", "DRC 1 1 2",
                    "DRC 2 1 16", "DRT 0 0 0", f"RTR {divisor}"):  # DRT 0: starts with WGO
            c.command(cmd)
        rate = self.servo_rate_hz() / divisor
        c.command(f"WGO {ax} 1")
        t_end = time.perf_counter() + u.size / rate
        while time.perf_counter() < t_end:
            time.sleep(min(0.1, max(0.0, t_end - time.perf_counter())))
            if progress is not None:
                progress(min(1.0, 1 - (t_end - time.perf_counter()) * rate / u.size))
        while c.query(f"WGO? {ax}")[0].strip().endswith("=1"):
            time.sleep(0.01)
        sample_time, rows = c.read_record([1, 2], u.size)
        n = rows.shape[0]
        period_ns = round(sample_time * 1e9)
        return {"t_ns": np.arange(1, n + 1, dtype=np.int64) * period_ns,
                "command": rows[:, 1].copy(), "displacement": rows[:, 0].copy(),
                ROUND_TRIP.name: np.zeros(n)}

    def close(self) -> None:
        if self._up:
            self._up = False
            if self.late:  # the record's instants are the clock's, not when the steps were
                print(f"warning: {self.late} of {self.steps} host-paced steps on {self.info.name} "
                      f"came more than a period late (the host, the link or the device was "
                      f"slower than {self.info.rate_hz:g} Hz): their commands were held "
                      "shorter than the log says; on a loaded machine, acquire again",
                      file=sys.stderr)
            try:  # leave the stage at rest while the link is still there
                self.client._write(f"SVA {self.axis} {self.info.rest_v:.6f}")
                self.client.raise_error("SVA (rest on close)")
            except RigError:
                pass
            self.client.close()


def is_rig(spec: str) -> bool:
    return spec.startswith(PREFIX)


assert math.isfinite(default_rate(115200))
