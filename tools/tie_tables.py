"""Tables I and II of `001_…` (Cheng et al., TIE) on the p753 simulator, through the CLI.

Table I: the hysteresis submodel (paper form, nb = 2, 5 neurons, Levenberg–Marquardt on
one-step error as in Algorithm 1) for na = 0, 3, 5, identified on the 1 Hz sine
u = 40 sin(2πt − π/2) + 50 V and tested on a fresh one. Table II: models identified on
varied-frequency data (a 1–200 Hz multisine over the same 10–90 V), tested on sines of
1–200 Hz: the cascade, the single NARMAX (default form) and ARX.

    .venv/bin/python tools/tie_tables.py [--workspace DIR]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

WB = [sys.executable, "-m", "workbench"]


def wb(ws: Path, *args) -> str:
    out = subprocess.run([*WB, *map(str, args), "--workspace", str(ws)], capture_output=True,
                         text=True)
    if out.returncode:
        raise SystemExit(f"workbench {' '.join(map(str, args))}: {out.stderr.strip()}")
    return out.stdout


def acquire(ws, name, *args):
    if not (ws / "runs" / f"{name}.mcap").exists():
        wb(ws, "acquire", "--plant", "p753", "--rate", "10000", "--out", f"runs/{name}.mcap",
           *args)


def evaluate(ws, model, log) -> dict:
    return json.loads(wb(ws, "evaluate", model, "--log", f"runs/{log}.mcap", "--json"))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--workspace", type=Path)
    args = parser.parse_args()
    ws = args.workspace or Path(tempfile.mkdtemp(prefix="tie-"))
    sine = ["--excitation", "sine", "--frequency", "1", "--amplitude", "40", "--offset", "50"]
    acquire(ws, "hys", *sine, "--duration", "6", "--seed", "1")
    acquire(ws, "hys_test", *sine, "--duration", "3", "--seed", "2")
    wb(ws, "datasets", "create", "hys", "--from", "runs/hys.mcap")
    print("Table I — hysteresis submodel on a 1 Hz sine (um)")
    print(f"  {'na':>3} {'one-step RMS':>13} {'free-run RMS':>13} {'free-run MAX':>13}")
    for na in (0, 3, 5):
        model = f"models/hys_na{na}"
        wb(ws, "train", "narmax", "--dataset", "hys", "--out", model, "--form", "paper",
           "--na", na, "--nb", 2, "--hidden", 5, "--creep", "none", "--loss", "one-step",
           "--force")
        r = evaluate(ws, model, "hys_test")
        print(f"  {na:>3} {r['one_step']['rmse']:>13.5f} {r['free_run']['rmse']:>13.5f} "
              f"{r['free_run']['max']:>13.5f}", flush=True)
    # varied frequencies within the hysteresis submodel's 10–90 V: a 1–200 Hz multisine
    acquire(ws, "dyn", "--excitation", "multisine", "--band", "1:200", "--amplitude", "40",
            "--offset", "50", "--duration", "20", "--seed", "3")
    wb(ws, "datasets", "create", "dyn", "--from", "runs/dyn.mcap")
    wb(ws, "train", "cascade", "--dataset", "dyn", "--hysteresis-dataset", "hys", "--out",
       "models/cascade", "--force")
    wb(ws, "train", "narmax", "--dataset", "dyn", "--out", "models/narmax", "--force")
    wb(ws, "train", "arx", "--dataset", "dyn", "--out", "models/arx", "--force")
    print("\nTable II — free-run RMS / MAX (um) on sines 40 sin(2πft − π/2) + 50 V")
    print(f"  {'f [Hz]':>6} {'cascade':>19} {'NARMAX':>19} {'ARX':>19}")
    for f in (1, 10, 50, 100, 200):
        acquire(ws, f"sine{f}", "--excitation", "sine", "--frequency", f, "--amplitude", "40",
                "--offset", "50", "--duration", str(max(1.0, 5 / f)), "--seed", "4")
        cells = []
        for m in ("cascade", "narmax", "arx"):
            r = evaluate(ws, f"models/{m}", f"sine{f}")["free_run"]
            cells.append(f"{r['rmse']:.4f} / {r['max']:.4f}")
        print(f"  {f:>6} {cells[0]:>19} {cells[1]:>19} {cells[2]:>19}", flush=True)
    print(f"\nworkspace: {ws}")


if __name__ == "__main__":
    main()
