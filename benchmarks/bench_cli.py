"""A 1 s NMPC trial from the command line: wall time and peak RSS of the whole process
(budget ≤ 2.5 s, ≤ 300 MB), against the same command in a process that also imports torch,
as every trial did while loading a NARMAX went through `torch.load` (4.8 s, 690 MB measured
before the redesign)."""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from pathlib import Path

PROBE = """
import resource, sys
{pre}
from workbench.cli import main
code = main(sys.argv[1:])
use = resource.getrusage(resource.RUSAGE_SELF)
print(use.ru_maxrss, use.ru_utime + use.ru_stime, file=sys.stderr)
sys.exit(code)
"""


def _model(root: Path) -> Path:
    from workbench.models import artifacts
    from workbench.models.features import Scales
    from workbench.models.narmax import NarmaxConfig, NarmaxModel, initial_theta

    config = NarmaxConfig()  # the default 10-neuron model, weights as training starts them
    model = NarmaxModel(config, Scales(60.0, 30.0, 0.5, 7.0, 3.5, 0.05), 10_000.0,
                        initial_theta(config, seed=1))
    ranges = {"command": [0.0, 120.0], "displacement": [0.0, 15.0]}
    return artifacts.save(model, root / "models" / "n", dataset={"id": "bench@v1",
                                                                 "ranges": ranges}, report={})


def _trial(root: Path, pre: str) -> tuple[float, float, float]:
    """(wall s, peak RSS MB, CPU s) of one CLI trial in a fresh process."""
    argv = ["trial", "--plant", "p753", "--controller", "nmpc", "--model", "models/n",
            "--reference", "sine", "--frequency", "10", "--amplitude", "2", "--offset", "4",
            "--duration", "1", "--rate", "10000", "--seed", "1", "--out", "runs/t.mcap",
            "--force", "--workspace", str(root)]
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-c", PROBE.format(pre=pre), *argv],
                          capture_output=True, text=True, check=True)
    rss_kb, cpu_s = proc.stderr.strip().splitlines()[-1].split()
    return time.perf_counter() - t0, int(rss_kb) / 1024, float(cpu_s)


def nmpc_trial() -> list[dict]:
    # the package's bytecode compiled, as pip does on install and Python on a first import
    # (unless PYTHONDONTWRITEBYTECODE, set on these VMs, forbids it: every run then compiled
    # the package's sources again, 0.1 s)
    import workbench

    subprocess.run([sys.executable, "-m", "compileall", "-q", str(Path(workbench.__file__).parent)],
                   check=True)
    with tempfile.TemporaryDirectory(dir=Path.cwd()) as tmp:
        root = Path(tmp)
        _model(root)
        _trial(root, "")  # numba's cache filled once, as on any machine after the first run
        runs = [_trial(root, "") for _ in range(3)]
        torch_runs = [_trial(root, "import torch") for _ in range(2)]
    wall, rss, cpu = (min(w for w, _, _ in runs), max(r for _, r, _ in runs),
                      min(c for _, _, c in runs))
    t_wall, t_rss, t_cpu = (min(w for w, _, _ in torch_runs), max(r for _, r, _ in torch_runs),
                            min(c for _, _, c in torch_runs))
    return [{"name": "1 s NMPC trial, CLI, wall", "value": wall, "unit": "s",
             "budget": "<= 2.5 s", "ok": wall <= 2.5, "ratio": t_wall / wall,
             "baseline": f"same with torch imported {t_wall:.2f} s"},
            # on a shared machine the wall time measures the neighbours; the process's CPU
            # time (user + sys) is what the trial itself cost
            {"name": "1 s NMPC trial, CLI, CPU", "value": cpu, "unit": "s",
             "budget": "<= 2.5 s", "ok": cpu <= 2.5, "ratio": t_cpu / cpu,
             "baseline": f"same with torch imported {t_cpu:.2f} s"},
            {"name": "1 s NMPC trial, CLI, peak RSS", "value": rss, "unit": "MB",
             "budget": "<= 300 MB", "ok": rss <= 300, "ratio": t_rss / rss,
             "baseline": f"same with torch imported {t_rss:.0f} MB"}]


BENCHMARKS = [nmpc_trial]
