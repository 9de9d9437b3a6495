"""Run every benchmark (``make bench``) and print a table: value, budget, baseline, ratio.

Each benchmark measures its baseline in the same process, since shared machines drift;
``--quick`` skips the hour-long acquisition.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
import bench_cli  # noqa: E402
import bench_control  # noqa: E402
import bench_datasets  # noqa: E402
import bench_export  # noqa: E402
import bench_identification  # noqa: E402
import bench_logs  # noqa: E402
import bench_memory  # noqa: E402
import bench_paper_controllers  # noqa: E402
import bench_rig  # noqa: E402
import bench_simulation  # noqa: E402
import bench_sweep  # noqa: E402
import bench_tuning  # noqa: E402
import bench_viz  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="skip the 1-hour memory run")
    args = parser.parse_args()
    suites = [bench_simulation, bench_logs, bench_datasets, bench_viz, bench_rig, bench_cli,
              bench_sweep]
    suites += [] if args.quick else [bench_memory, bench_identification, bench_control,
                                    bench_paper_controllers, bench_export, bench_tuning]
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python "
          f"{platform.python_version()}")
    print(f"{'benchmark':<38} {'value':>14}  {'budget':<13} {'ratio':>8}  baseline")
    failed = 0
    for suite in suites:
        for bench in suite.BENCHMARKS:
            results = bench()
            for r in results if isinstance(results, list) else [results]:
                mark = "ok" if r["ok"] else "MISS"
                failed += not r["ok"]
                print(f"{r['name']:<38} {r['value']:>8.2f} {r['unit']:<6} {r['budget']:<13} "
                      f"{r['ratio']:>7.1f}x  {r['baseline']}  [{mark}]", flush=True)
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
