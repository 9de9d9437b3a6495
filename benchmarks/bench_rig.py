"""Rig budget: the GCS client's own overhead per host-paced step (SVA + POS?) ≤ 50 µs beyond
the link, measured against raw reads and writes of the same bytes on the same emulated pty
(emulator at 10 Mbaud, so the wire time is negligible)."""

from __future__ import annotations

import threading
import time

import serial

from workbench.composition import make_plant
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


def record_parsing() -> dict:
    """``DRR?`` download parsing, 1 M values (two tables), against float() per value."""
    import numpy as np

    from workbench.rigs.gcs import parse_record

    rng = np.random.default_rng(0)
    rows = [f"{a:.6f} {b:.6f}" for a, b in rng.normal(size=(500_000, 2))]
    lines = ["# TYPE = 1", "# DIM = 2", "# END_HEADER", *rows]
    t0 = time.perf_counter()
    _, values = parse_record(lines)
    ours = values.size / (time.perf_counter() - t0)
    t0 = time.perf_counter()
    slow = [[float(v) for v in row.split()] for row in rows[:50_000]]
    baseline = 2 * len(slow) / (time.perf_counter() - t0)
    return {"name": "DRR? record parsing", "value": ours / 1e6, "unit": "M/s",
            "budget": ">= 1 M values/s", "ok": ours >= 1e6, "ratio": ours / baseline,
            "baseline": f"float() per value: {baseline / 1e6:.2f} M/s"}


BENCHMARKS = [client_overhead, record_parsing]
