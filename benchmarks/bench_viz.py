"""Rerun budget: a session log converted to .rrd (`workbench view --save`) at >= 500 k
samples/s, against logging one sample per ``rec.log`` call in the same process."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np
import rerun as rr

from bench_logs import CHANNELS, _data
from workbench.logs import SessionWriter, read_log
from workbench.viz import stream
from workbench.viz.session import log_sessions


def log_to_rrd() -> dict:
    n = 1_000_000
    with tempfile.TemporaryDirectory() as tmp:
        log_path = Path(tmp) / "s.mcap"
        data = _data(n)
        with SessionWriter(log_path, session={"kind": "bench"}, streams={"/samples": CHANNELS}
                           ) as log:
            for s in range(0, n, 10_000):
                log.write("/samples", {k: v[s:s + 10_000] for k, v in data.items()})
        t0 = time.perf_counter()
        rec = stream.open_stream(stream.ViewerSpec("save", str(Path(tmp) / "s.rrd")),
                                 name="bench")
        log_sessions(rec, [read_log(log_path)])
        stream.close(rec)
        ours = n / (time.perf_counter() - t0)
        m = 20_000
        t0 = time.perf_counter()
        rec = rr.RecordingStream("workbench-bench")
        rec.save(str(Path(tmp) / "per_sample.rrd"))
        names = [c.name for c in CHANNELS[1:]]
        for i in range(m):
            rec.set_time("time", duration=np.timedelta64(int(data["t_ns"][i]), "ns"))
            for name in names:
                rec.log(f"signals/{name}", rr.Scalars(float(data[name][i])))
        rec.flush()
        rec.disconnect()
        per_sample = m / (time.perf_counter() - t0)
    return {"name": "session log -> .rrd (t + 3 channels)", "value": ours / 1e6, "unit": "M/s",
            "budget": ">= 0.5 M/s", "ok": ours >= 5e5, "ratio": ours / per_sample,
            "baseline": f"one rec.log per sample: {per_sample / 1e3:.1f} k/s"}


BENCHMARKS = [log_to_rrd]
