"""Rig budget: the GCS client's own overhead per host-paced step (SVA + POS?) ≤ 50 µs beyond
the link, measured against raw reads and writes of the same bytes on the same emulated pty
(emulator at 10 Mbaud, so the wire time is negligible)."""

from __future__ import annotations

import threading
import time

import serial

from workbench.plants import make_plant
from workbench.rigs.emulator import Device, PtyServer
from workbench.rigs.gcs import GcsClient


def client_overhead() -> dict:
    server = PtyServer(Device(make_plant("p753"), name="p753"), baud=10_000_000)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    c = GcsClient(server.tty, baud=115200, timeout_s=1.0)
    c.command("SVO 1 0")
    n = 2000
    t0 = time.perf_counter()
    for k in range(n):
        c._write(f"SVA 1 {10 + (k % 50):.6f}")
        c.values("POS?")
    ours = (time.perf_counter() - t0) / n
    raw = serial.Serial(server.tty, timeout=1.0)
    t0 = time.perf_counter()
    for k in range(n):
        raw.write(f"SVA 1 {10 + (k % 50):.6f}\nPOS? 1\n".encode())
        raw.read_until(b"\n")
    baseline = (time.perf_counter() - t0) / n
    raw.close()
    c.close()
    overhead_us = (ours - baseline) * 1e6
    return {"name": "GCS client overhead per host-paced step", "value": overhead_us,
            "unit": "us", "budget": "<= 50 us", "ok": overhead_us <= 50,
            "ratio": ours / baseline, "baseline": f"raw pyserial step {baseline * 1e6:.0f} us, "
            f"client step {ours * 1e6:.0f} us"}


BENCHMARKS = [client_overhead]
