"""A 16-trial matrix sweep (`workbench run`): serial against ``--jobs 2`` (budget: ≥ 1.7× on two
cores), and Ray's costs: starting a local Ray of 2 CPUs, and the overhead per task of a
trivial call. Both runs are measured here, in this process's machine state; wall and CPU
time (user + sys of every process the run started) are printed, since a shared machine
inflates the wall times and the speed-up with them.

    python benchmarks/bench_sweep.py [--duration S]

Each trial is ``--duration`` seconds at 10 kHz (default 10 s): a worker pays ~3.5 s of CPU for
its imports and compiled kernels once, so a sweep of trials much shorter than that is bound by
start-up, not by the trials (see docs/sweeps.md).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

RECIPE = """\
[pipeline]
name = "bench"

[stage.trial]
verb = "trial"
plant = "p753"
controller = "pid"
set = ["kp=0.5", "ki=3000", "kd=0"]
reference = "sine"
frequency = "${{f}}"
amplitude = 4
offset = 4
duration = {duration}
out = "runs/t_${{f}}_${{seed}}.mcap"

[stage.trial.matrix]
f = [1, 10, 50, 100]
seed = [1, 2, 3, 4]
"""


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _sweep(root: Path, jobs: int, duration: float) -> tuple[float, float]:
    """(wall s, CPU s) of one `workbench run` of the 16-cell recipe in a fresh workspace."""
    recipe = root / "bench.toml"
    recipe.write_text(RECIPE.format(duration=duration))
    ws = root / f"ws{jobs}"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    cpu0, t0 = _children_cpu(), time.perf_counter()
    subprocess.run([sys.executable, "-m", "workbench", "run", str(recipe), "--workspace",
                    str(ws), "--jobs", str(jobs)], check=True, env=env,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t0, _children_cpu() - cpu0


def _metrics(ws: Path) -> dict:
    sys.path.insert(0, str(ROOT))
    from workbench.logs import read_log
    return {p.name: read_log(p, topics=set()).end["metrics"] for p in sorted(ws.glob("runs/*.mcap"))}


def bench_sweep(duration: float = 10.0) -> list[dict]:
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        wall1, cpu1 = _sweep(root, 1, duration)
        wall2, cpu2 = _sweep(root, 2, duration)
        same = _metrics(root / "ws1") == _metrics(root / "ws2")
    ratio = wall1 / wall2
    base = f"serial {wall1:.1f} s wall / {cpu1:.1f} s CPU; --jobs 2 CPU {cpu2:.1f} s"
    return [{"name": "16-trial sweep, --jobs 2 speed-up", "value": ratio, "unit": "x",
             "budget": ">= 1.7x", "ratio": ratio, "ok": ratio >= 1.7 and same,
             "baseline": base + ("" if same else "; RESULTS DIFFER")},
            {"name": "16-trial sweep, --jobs 2, wall", "value": wall2, "unit": "s",
             "budget": "-", "ratio": wall1 / wall2, "ok": same, "baseline": base}]


def _noop(x):
    return x


def bench_ray(tasks: int = 200) -> list[dict]:
    try:
        import ray  # noqa: F401
    except ImportError:
        return []
    sys.path.insert(0, str(ROOT))
    from workbench.executor import ExecutorSpec, RaySession, map_calls

    spec = ExecutorSpec("ray", 2)
    t0 = time.perf_counter()
    session = RaySession(spec, env={"PYTHONPATH": str(ROOT)}).__enter__()
    started = time.perf_counter() - t0
    try:
        list(map_calls(json.loads, ["1"] * 4, spec, session=session))  # workers up and warm
        t0 = time.perf_counter()
        list(map_calls(json.loads, ["1"] * tasks, spec, session=session))
        per_task_ms = (time.perf_counter() - t0) / tasks * 1e3
    finally:
        t0 = time.perf_counter()
        session.__exit__(None, None, None)
        stopped = time.perf_counter() - t0
    return [{"name": "Ray local start (2 CPUs), wall", "value": started, "unit": "s",
             "budget": "-", "ratio": 1.0, "ok": True, "baseline": f"shutdown {stopped:.1f} s"},
            {"name": "Ray per-task overhead, wall", "value": per_task_ms, "unit": "ms",
             "budget": "-", "ratio": 1.0, "ok": True,
             "baseline": f"{tasks} trivial tasks on 2 warm workers"}]


BENCHMARKS = [bench_sweep, bench_ray]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--duration", type=float, default=10.0, help="seconds per trial")
    args = parser.parse_args()
    cpu0 = time.process_time()
    failed = 0
    for r in bench_sweep(args.duration) + bench_ray():
        failed += not r["ok"]
        print(f"{r['name']:<38} {r['value']:>8.2f} {r['unit']:<3} {r['budget']:<8} "
              f"{r['baseline']}  [{'ok' if r['ok'] else 'MISS'}]", flush=True)
    print(f"(this process: {time.process_time() - cpu0:.1f} s CPU; load average "
          f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores: wall times are contended)")
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
