"""A GCS controller as a Plant: ``--plant gcs:/dev/ttyUSB0[?baud=115200&axis=1&rate=HZ]``.

Host-paced: each step waits for its tick of the control clock, sets the open-loop voltage
(``SVA``) and reads the position (``POS?``); the measurement therefore arrives one link round
trip after the command — the delayed feedback of `000_…`. The default rate is the largest of
a few round numbers that leaves 40 % margin over what the baud rate can carry for one step
(a fixed number, so models identified on one session fit the next); every step's round trip
is logged (``round_trip_us``) and late ticks are counted. Limits come from the device
(``VMI?``/``VMA?``, ``TMN?``/``TMX?``) and every command is clamped to them before it is sent.
Closing sets the rest voltage while the link is up.
"""

from __future__ import annotations

import math
import time

from workbench.errors import ConfigError, RigError
from workbench.plants.protocol import PlantInfo, Sample, SteppedPlant, check_command
from workbench.rigs.gcs import PREFIX, GcsClient, parse_spec
from workbench.signals import Channel, Role

ROUND_TRIP = Channel("round_trip_us", "us", Role.STATE,
                     "host-paced step: SVA sent to POS? answered, wall clock")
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
                                          "travel_um": list(self.travel)})
        self.late = 0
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
        u = self._clamp(command_v)
        self.k += 1
        period = 1.0 / self.info.rate_hz
        wait = self.t0 + (self.k - 1) * period - time.perf_counter()
        if wait > 0:
            time.sleep(wait)
        elif wait < -period:
            self.late += 1
        t0 = time.perf_counter()
        self.client._write(f"SVA {self.axis} {u:.6f}")  # not ERR?-checked: one trip per step
        y = self.client.values("POS?", self.axis)
        rtt = (time.perf_counter() - t0) * 1e6
        return Sample(self.k * self.info.period_ns, u, y, {ROUND_TRIP.name: rtt})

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
            try:  # leave the stage at rest while the link is still there
                self.client._write(f"SVA {self.axis} {self.info.rest_v:.6f}")
                self.client.raise_error("SVA (rest on close)")
            except RigError:
                pass
            self.client.close()


def is_rig(spec: str) -> bool:
    return spec.startswith(PREFIX)


assert math.isfinite(default_rate(115200))
