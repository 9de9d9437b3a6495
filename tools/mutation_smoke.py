"""Mutation smoke check: does the test suite catch deliberate breakages of what matters?

Each mutant below is one small edit to the package — a metric, the NMPC's cost, the PID's
anti-windup, the creep inversion, the divergence detector, the log reader, the conformance
check, the recipes' bands, the rig's clamp, the stick–slip controller — made in a temporary
copy of the project (the working tree is never touched). The test files that hold that
behaviour are run against the copy; a mutant is *caught* when they fail (pytest exit 1),
*survived* when they pass, and *error* for anything else (collection or an edit that no
longer applies: the script's list is out of date — fix it).

    .venv/bin/python tools/mutation_smoke.py [--only NAME[,NAME…]] [--list] [--keep]

Last run (issue 23, 2026-12-16, on the shared 2-core VM beside the full suite): 14 of 14
caught, 1071 s wall, 315 s of CPU. Before it, 11 of 14; two of the three survivors were
``nmpc-cost-rho`` and ``creep-inversion``, caught now by
``test_algorithm2_minimises_eq11_with_its_move_suppression_term`` (J against a plain-numpy
eq. 11) and ``test_the_creep_bank_takes_in_a_step_as_its_closed_form``. ``metrics-fit`` runs
the whole of test_families.py (its trained models): 10 of the 18 minutes.

Not part of ``make test``: each mutant re-runs its tests (numba re-compiles the mutated
module), a few minutes in all on 2 cores. Exit code 0 when every mutant is caught, 1 when
one survives, 2 for an error.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
COPIED = ("workbench", "tests", "docs", "pipelines", "pyproject.toml")


@dataclass(frozen=True)
class Mutant:
    name: str
    path: str         # file in the package
    old: str          # exact text, found exactly once
    new: str
    tests: tuple[str, ...]  # pytest node ids or files that must catch it
    what: str


MUTANTS = (
    Mutant("metrics-rmse", "workbench/metrics.py",
           '"rmse": float(np.sqrt(np.mean(e * e))),',
           '"rmse": float(np.sqrt(np.mean(e * e))) * 0.5,',
           ("tests/test_metrics.py",),
           "tracking() RMSE halved"),
    Mutant("metrics-stream-rmse", "workbench/metrics.py",
           '"rmse": float(np.sqrt(self.sq / self.n)),',
           '"rmse": float(np.sqrt(self.sq / self.n)) * 0.5,',
           ("tests/test_metrics.py",),
           "a trial's streamed RMSE halved (every tracking figure, every ratio kept)"),
    Mutant("metrics-fit", "workbench/metrics.py",
           "100.0 * (1.0 - float(np.linalg.norm(e)) / dev)",
           "100.0 * (1.0 - 0.5 * float(np.linalg.norm(e)) / dev)",
           ("tests/test_metrics.py", "tests/test_families.py"),
           "identification fit % inflated"),
    Mutant("free-run-constant", "workbench/evaluation.py",
           "free = model.simulate(r.inputs, y_init=r.outputs)",
           "free = np.full(r.inputs.size, float(np.mean(r.outputs)))",
           ("tests/test_families.py::test_cascade_uses_both_datasets",
            "tests/test_families.py::test_gru_inverse_model", "tests/test_headlines.py"),
           "every model's free run replaced by a constant (the measured mean)"),
    Mutant("passd-bias", "workbench/control/passd.py",
           "            wanted = y + e\n",
           "            wanted = y + e + 0.02\n",
           ("tests/test_headlines.py::test_readme_stick_slip_positioning",
            "tests/test_passd.py::test_positions_the_end_effector_far_beyond_the_stroke"),
           "the sub-step phase aims 20 nm past the target (inside 004_…'s 50 nm bar)"),
    Mutant("nmpc-cost-rho", "workbench/control/nmpc_kernels.py",
           "        J += rho_n * v * v\n",
           "        J += 0.0 * rho_n * v * v\n",
           ("tests/test_control.py::test_algorithm2_lowers_the_criterion_within_its_iteration_cap",
            "tests/test_control.py::test_nmpc_predictor_is_the_model_and_its_derivatives_are_exact",
            "tests/test_control.py::test_algorithm2_minimises_eq11_with_its_move_suppression_term"),
           "the NMPC's move-suppression term ρ·Σ(Δu/σu)² dropped from its cost (the gradient keeps it)"),
    Mutant("pid-anti-windup", "workbench/control/pid.py",
           "self.i += (0.0 if pushing else self.ki * self.ts * e) + self.kt * (u - raw)",
           "self.i += self.ki * self.ts * e",
           ("tests/test_control.py::test_pid_anti_windup_recovers_from_saturation",),
           "the PID integrates through saturation (no conditional integration, no back-calculation)"),
    Mutant("creep-inversion", "workbench/models/narmax_runtime.py",
           "        z[q] = ca[q] * z[q] + (1.0 - ca[q]) * ync\n    for i",
           "        z[q] = ca[q] * z[q]\n    for i",
           ("tests/test_control.py::test_nmpc_predictor_is_the_model_and_its_derivatives_are_exact",
            "tests/test_control.py::test_the_creep_bank_takes_in_a_step_as_its_closed_form"),
           "the creep states stop taking in the measured creep-free output"),
    Mutant("divergence", "workbench/loop.py",
           "if above >= divergence.samples:",
           "if above >= 100 * divergence.samples:",
           ("tests/test_control.py::test_a_diverging_trial_stops_safely_with_a_complete_log",),
           "the divergence detector waits 100× longer than its 5 ms"),
    Mutant("log-truncated", "workbench/logs/reader.py",
           '        if not self.complete:\n            return "truncated"\n',
           '        if not self.complete:\n            return "completed"\n',
           ("tests/test_logs_crash.py",),
           "a log cut short reads back as completed"),
    Mutant("conformance-clip", "workbench/plants/conformance.py",
           "if applied.min() < lo or applied.max() > hi:",
           "if applied.min() < lo - 1e9 or applied.max() > hi + 1e9:",
           ("tests/test_plant_conformance.py",),
           "the conformance check no longer notices an unclipped command"),
    Mutant("rig-clamp", "workbench/rigs/plant.py",
           "return min(self.info.command_max_v, max(self.info.command_min_v, check_command(u)))",
           "return check_command(u)",
           ("tests/test_plant_conformance.py",),
           "the GCS rig sends commands beyond the device's VMI?/VMA?"),
    Mutant("recipe-bands", "workbench/pipeline/report.py",
           'verdict = "within" if lo <= value <= hi else "OUTSIDE"',
           'verdict = "within" if lo <= value else "OUTSIDE"',
           ("tests/test_pipeline_expect.py",),
           "report.md misses a figure above its recorded band"),
    Mutant("twin-reset", "workbench/models/twin.py",
           "        self.state.reset(self._rest_y, self.info.rest_v)\n",
           "",
           ("tests/test_plant_conformance.py",),
           "the model twin keeps its history across reset()"),
)


def _copy(dest: Path) -> None:
    for name in COPIED:
        src = ROOT / name
        if src.is_dir():  # keep numba's caches and mtimes: only the mutated file re-compiles
            shutil.copytree(src, dest / name, ignore=shutil.ignore_patterns(".pytest_cache"))
        else:
            shutil.copy2(src, dest / name)


def _apply(root: Path, m: Mutant) -> str | None:
    path = root / m.path
    text = path.read_text()
    if text.count(m.old) != 1:
        return f"{m.path}: the text to mutate occurs {text.count(m.old)} times (expected once)"
    path.write_text(text.replace(m.old, m.new))
    return None


def run(m: Mutant, *, keep: bool) -> tuple[str, float, str]:
    """(verdict, seconds, detail) of one mutant."""
    tmp = Path(tempfile.mkdtemp(prefix=f"mutant-{m.name}-"))
    try:
        _copy(tmp)
        problem = _apply(tmp, m)
        if problem:
            return "error", 0.0, problem
        t0 = time.perf_counter()
        env = {**os.environ, "PYTHONPATH": str(tmp)}
        proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                               "-p", "no:xdist", *m.tests], cwd=tmp, env=env,
                              capture_output=True, text=True)
        seconds = time.perf_counter() - t0
        failed = [ln.split(" - ")[0].split("::")[-1] for ln in proc.stdout.splitlines()
                  if ln.startswith(("FAILED", "ERROR"))]
        summary = proc.stdout.strip().splitlines()[-1] if proc.stdout.strip() else proc.stderr
        verdict = {0: "SURVIVED", 1: "caught"}.get(proc.returncode, "error")
        detail = summary.strip("= ") + (f"; failed: {', '.join(failed)}" if failed else "")
        return verdict, seconds, detail[:300]
    finally:
        if not keep:
            shutil.rmtree(tmp, ignore_errors=True)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--only", help="comma-separated mutant names (default: all)")
    parser.add_argument("--list", action="store_true", help="list the mutants and exit")
    parser.add_argument("--keep", action="store_true", help="keep each mutated copy")
    args = parser.parse_args(argv)
    chosen = list(MUTANTS)
    if args.only:
        names = {n.strip() for n in args.only.split(",")}
        unknown = names - {m.name for m in MUTANTS}
        if unknown:
            print(f"--only: no mutant {sorted(unknown)[0]!r}; see --list", file=sys.stderr)
            return 2
        chosen = [m for m in MUTANTS if m.name in names]
    if args.list:
        for m in chosen:
            print(f"{m.name:<18} {m.path:<36} {m.what}")
        return 0
    verdicts = []
    print("| mutant | breakage | tests | verdict | s | pytest |\n|---|---|---|---|---:|---|")
    for m in chosen:
        verdict, seconds, detail = run(m, keep=args.keep)
        verdicts.append(verdict)
        tests = ", ".join(t.split("::")[-1] for t in m.tests)
        print(f"| {m.name} | {m.what} | {tests} | {verdict} | {seconds:.0f} | {detail} |",
              flush=True)
    caught = verdicts.count("caught")
    print(f"\n{caught} of {len(verdicts)} mutants caught")
    if "error" in verdicts:
        return 2
    return 0 if caught == len(verdicts) else 1


if __name__ == "__main__":
    sys.exit(main())
