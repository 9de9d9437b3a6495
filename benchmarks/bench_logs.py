"""Session log throughput, format 2 (protobuf blocks, bounded chunks, window-mean preview) vs
one JSON message per sample (time + 3 channels).

Budgets: write >= 3 M samples/s, read into polars >= 5 M samples/s (wall clock, as `make bench`
has always measured), the best of three runs — as `bench_cli` takes its trials' — since the
VM's speed drifts by a third between runs. The CPU time of the same run is printed beside it:
on a shared machine the wall clock is inflated by the other processes, the CPU time much less.
"""

from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path

import numpy as np
import polars as pl
from mcap.reader import make_reader
from mcap.writer import Writer

from workbench.logs import SessionWriter, read_log
from workbench.signals import COMMAND, DISPLACEMENT, T_NS, TRUE_DISPLACEMENT

CHANNELS = (T_NS, COMMAND, DISPLACEMENT, TRUE_DISPLACEMENT)


def _data(n: int):
    rng = np.random.default_rng(0)
    return {"t_ns": np.arange(1, n + 1, dtype=np.int64) * 100_000, "command": rng.normal(size=n),
            "displacement": rng.normal(size=n), "true_displacement": rng.normal(size=n)}


class _Clock:
    """Wall-clock and CPU seconds of a block of code."""

    def __enter__(self):
        self.wall, self.cpu = time.perf_counter(), time.process_time()
        return self

    def __exit__(self, *exc):
        self.wall, self.cpu = time.perf_counter() - self.wall, time.process_time() - self.cpu


def _ours(path: Path, data, block=1000) -> tuple[_Clock, _Clock]:
    n = data["t_ns"].size
    with _Clock() as write:
        with SessionWriter(path, session={"kind": "bench"}, streams={"/samples": CHANNELS},
                           force=True) as log:
            for s in range(0, n, block):
                log.write("/samples", {k: v[s:s + block] for k, v in data.items()})
    with _Clock() as read:
        frame = read_log(path).frame()
    assert frame.height == n
    return write, read


def _json_per_sample(path: Path, data) -> tuple[float, float]:
    n = data["t_ns"].size
    rows = [dict(zip(data, r)) for r in zip(*(v.tolist() for v in data.values()))]
    t0 = time.perf_counter()
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("sample", "jsonschema", b"{}")
        cid = w.register_channel("/samples", "json", sid)
        for row in rows:
            w.add_message(cid, log_time=row["t_ns"], publish_time=row["t_ns"],
                          data=json.dumps(row).encode())
        w.finish()
    write = n / (time.perf_counter() - t0)
    t0 = time.perf_counter()
    with open(path, "rb") as f:
        decoded = [json.loads(m.data) for _, _, m in make_reader(f).iter_messages()]
    pl.DataFrame(decoded)
    read = n / (time.perf_counter() - t0)
    return write, read


def logs() -> list[dict]:
    n = 2_000_000
    data = _data(n)
    with tempfile.TemporaryDirectory() as tmp:
        runs = [_ours(Path(tmp) / f"ours{k}.mcap", data) for k in range(3)]  # no file replaced
        base = _json_per_sample(Path(tmp) / "json.mcap", _data(100_000))
    write = min((w for w, _ in runs), key=lambda c: c.wall)
    read = min((r for _, r in runs), key=lambda c: c.wall)
    w, r = n / write.wall, n / read.wall
    return [
        {"name": "log write (t + 3 channels)", "value": w / 1e6, "unit": "M samples/s",
         "budget": ">= 3", "ok": w >= 3e6,
         "baseline": f"JSON per sample {base[0] / 1e3:.0f} k/s; CPU time "
                     f"{n / write.cpu / 1e6:.2f} M/s", "ratio": w / base[0]},
        {"name": "log read into polars", "value": r / 1e6, "unit": "M samples/s",
         "budget": ">= 5", "ok": r >= 5e6,
         "baseline": f"JSON per sample {base[1] / 1e3:.0f} k/s; CPU time "
                     f"{n / read.cpu / 1e6:.2f} M/s", "ratio": r / base[1]},
    ]


BENCHMARKS = (logs,)
