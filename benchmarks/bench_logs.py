"""Session log throughput: columnar blocks vs one JSON message per sample (time + 3 channels).

Budgets: write >= 1 M samples/s, read into polars >= 2 M samples/s.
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


def _ours(path: Path, data, block=1000) -> tuple[float, float]:
    n = data["t_ns"].size
    t0 = time.perf_counter()
    with SessionWriter(path, session={"kind": "bench"}, streams={"/samples": CHANNELS},
                       force=True) as log:
        for s in range(0, n, block):
            log.write("/samples", {k: v[s:s + block] for k, v in data.items()})
    write = n / (time.perf_counter() - t0)
    t0 = time.perf_counter()
    frame = read_log(path).frame()
    read = n / (time.perf_counter() - t0)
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
    with tempfile.TemporaryDirectory() as tmp:
        ours = _ours(Path(tmp) / "ours.mcap", _data(2_000_000))
        base = _json_per_sample(Path(tmp) / "json.mcap", _data(100_000))
    return [
        {"name": "log write (t + 3 channels)", "value": ours[0] / 1e6, "unit": "M samples/s",
         "budget": ">= 1", "ok": ours[0] >= 1e6,
         "baseline": f"JSON per sample {base[0] / 1e3:.0f} k/s", "ratio": ours[0] / base[0]},
        {"name": "log read into polars", "value": ours[1] / 1e6, "unit": "M samples/s",
         "budget": ">= 2", "ok": ours[1] >= 2e6,
         "baseline": f"JSON per sample {base[1] / 1e3:.0f} k/s", "ratio": ours[1] / base[1]},
    ]


BENCHMARKS = (logs,)
