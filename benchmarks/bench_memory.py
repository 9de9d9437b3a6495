"""Peak RSS of a simulated 10 kHz acquisition: 1 minute vs 1 hour (budget: < 1 GB, flat).

Each run is a fresh `workbench acquire` process; its peak RSS comes from getrusage. The 1-hour
run is the baseline here: the ratio says how much more memory sixty times the data needs.
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from pathlib import Path

PROBE = """
import resource, sys
from workbench.cli import main
code = main(sys.argv[1:])
print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, file=sys.stderr)
sys.exit(code)
"""


def _peak_rss_mb(duration_s: float, out: Path) -> tuple[float, float]:
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-c", PROBE, "acquire", "--plant", "p753",
                           "--duration", str(duration_s), "--rate", "10000", "--seed", "1",
                           "--out", str(out), "--force"], capture_output=True, text=True,
                          check=True)
    return int(proc.stderr.strip().splitlines()[-1]) / 1024, time.perf_counter() - t0


def memory() -> list[dict]:
    with tempfile.TemporaryDirectory(dir=Path.cwd()) as tmp:
        short, _ = _peak_rss_mb(60, Path(tmp) / "short.mcap")
        long, elapsed = _peak_rss_mb(3600, Path(tmp) / "long.mcap")
        size_gb = (Path(tmp) / "long.mcap").stat().st_size / 1e9
    return [{"name": "acquire 1 h @ 10 kHz peak RSS", "value": long, "unit": "MB",
             "budget": "< 1000, flat", "ok": long < 1000 and long < 1.25 * short,
             "baseline": f"1 min: {short:.0f} MB ({elapsed:.0f} s, {size_gb:.2f} GB log)",
             "ratio": long / short}]


def _trial_rss_mb(duration_s: float, out: Path) -> float:
    proc = subprocess.run([sys.executable, "-c", PROBE, "trial", "--plant", "p753",
                           "--controller", "pid", "--set", "kp=5", "--set", "ki=50000",
                           "--reference", "sine", "--frequency", "10", "--amplitude", "4",
                           "--offset", "4", "--duration", str(duration_s), "--rate", "10000",
                           "--seed", "1", "--out", str(out), "--force"], capture_output=True,
                          text=True, check=True)
    return int(proc.stderr.strip().splitlines()[-1]) / 1024


def trial_memory() -> dict:
    """A trial streams its log and its metrics: 10 s vs 300 s of 10 kHz PID control."""
    with tempfile.TemporaryDirectory(dir=Path.cwd()) as tmp:
        short = _trial_rss_mb(10, Path(tmp) / "short.mcap")
        long = _trial_rss_mb(300, Path(tmp) / "long.mcap")
    return {"name": "trial 5 min @ 10 kHz peak RSS", "value": long, "unit": "MB",
            "budget": "flat", "ok": long < 1.25 * short, "ratio": long / short,
            "baseline": f"10 s: {short:.0f} MB"}


BENCHMARKS = (memory, trial_memory)
