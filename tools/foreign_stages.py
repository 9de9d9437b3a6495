"""Control on stages that are not presets, simulated and behind `rig emulate` (issue 18, part 2).

For each foreign stage (`tests/stages/*.py`, and `../shared/stages/duhem_stage.py` where it is
beside this checkout), as a new user would: acquire a multisine, `datasets create`, `train
narmax` with its defaults, then a 1 Hz, 6 µm sine with the robust PID and with the NMPC —
first on the plugin simulated at its own rate, then (``--emulated``) served by `rig emulate`
on a pty and driven host-paced at 100 Hz over 115200 baud. Prints one Markdown table: measured
and true RMSE (true where the plant knows it) and the PID/NMPC ratios.

    .venv/bin/python tools/foreign_stages.py [--workspace DIR] [--emulated] [--only NAME]

Slow: each default NARMAX takes minutes; the emulated runs are wall-clock bound (60 s of
acquisition each).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
STAGES = ROOT / "tests" / "stages"
SHARED = next((p / "shared" / "stages" for p in (ROOT.parent, ROOT.parent.parent)
               if (p / "shared" / "stages" / "duhem_stage.py").exists()), None)
# name: (spec, excitation band [Hz], trial offset and amplitude [um])
STAGE_TABLE = {
    "duhem": ("py:duhem_stage:DuhemStage", "0.5:100", 14.0, 8.0),
    "prandtl-ishlinskii": ("py:pi_stage:PrandtlIshlinskiiStage", "0.5:100", 10.0, 6.0),
    "creep-resonance": ("py:creep_stage:CreepResonanceStage", "0.5:100", 10.0, 6.0),
    "mid-period": ("py:midperiod_stage:MidPeriodStage", "0.5:40", 10.0, 6.0),
    "late-jitter": ("py:late_stage:LateJitterStage", "0.5:40", 10.0, 6.0),
}


def env() -> dict:
    paths = [str(ROOT), str(STAGES)] + ([str(SHARED)] if SHARED else [])
    return {**os.environ, "PYTHONPATH": os.pathsep.join(paths)}


def wb(ws: Path, *args, timeout: float = 3600) -> str:
    out = subprocess.run([sys.executable, "-m", "workbench", *map(str, args), "--workspace",
                          str(ws)], capture_output=True, text=True, env=env(), timeout=timeout)
    if out.returncode not in (0, 3):
        raise SystemExit(f"workbench {' '.join(map(str, args))}: {out.stderr.strip()}")
    return out.stdout


def run_stage(ws: Path, name: str, plant: str, band: str, offset: float, amplitude: float,
              tag: str, duration: float) -> dict:
    wb(ws, "acquire", "--plant", plant, "--excitation", "multisine", "--band", band,
       "--duration", duration, "--seed", 31, "--out", f"runs/{tag}.mcap", "--force")
    version = wb(ws, "datasets", "create", tag, "--from", f"runs/{tag}.mcap").split()[0]
    trained = json.loads(wb(ws, "train", "narmax", "--dataset", version, "--out",
                            f"models/{tag}", "--force", "--json"))
    row = {"stage": name, "plant": tag, "latency": trained.get("latency", {})}
    for controller in ("pid", "nmpc"):
        s = json.loads(wb(ws, "trial", "--plant", plant, "--controller", controller, "--model",
                          f"models/{tag}", "--reference", "sine", "--frequency", 1,
                          "--amplitude", amplitude, "--offset", offset, "--duration", 4,
                          "--seed", 3, "--out", f"runs/{tag}_{controller}.mcap", "--force",
                          "--json"))
        row[controller] = {"status": s["status"], "rmse": s["rmse"],
                           "true": (s.get("metrics_true") or {}).get("rmse")}
    return row


def emulated(ws: Path, name: str, plant: str, offset: float, amplitude: float) -> dict:
    link = ws / f"{name}.link"
    proc = subprocess.Popen([sys.executable, "-m", "workbench", "rig", "emulate", "--plant",
                             plant, "--link", str(link)], env=env(), stdout=subprocess.DEVNULL,
                            stderr=subprocess.STDOUT)
    try:
        for _ in range(600):
            if link.exists():
                break
            time.sleep(0.1)
        wb(ws, "rig", "check", f"gcs:{link}", "--trips", 50)
        return run_stage(ws, name, f"gcs:{link}", "0.5:40", offset, amplitude, f"{name}-rig",
                         60)
    finally:
        proc.kill()
        proc.wait()


def table(rows: list[dict]) -> str:
    head = ("| stage | latency | PID measured | NMPC measured | PID/NMPC | PID true | NMPC true "
            "| PID/NMPC (true) |\n|---|---|---|---|---|---|---|---|\n")

    def nm(v):
        return "—" if v is None else f"{v * 1e3:.1f} nm"

    def ratio(a, b):
        return "—" if a is None or b is None or not b > 0 else f"{a / b:.1f}×"

    body = []
    for r in rows:
        p, n, lat = r["pid"], r["nmpc"], r["latency"]
        status = "" if p["status"] == n["status"] == "completed" else \
            f" ({p['status']}/{n['status']})"
        body.append(f"| {r['plant']}{status} | {lat.get('s', 0) * 1e3:.3g} ms "
                    f"{lat.get('source', '')} | {nm(p['rmse'])} | {nm(n['rmse'])} | "
                    f"{ratio(p['rmse'], n['rmse'])} | {nm(p['true'])} | {nm(n['true'])} | "
                    f"{ratio(p['true'], n['true'])} |")
    return head + "\n".join(body) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--workspace", type=Path)
    parser.add_argument("--emulated", action="store_true", help="also behind rig emulate")
    parser.add_argument("--only", help="one stage of " + ", ".join(STAGE_TABLE))
    args = parser.parse_args()
    ws = args.workspace or Path(tempfile.mkdtemp(prefix="foreign-"))
    ws.mkdir(parents=True, exist_ok=True)
    rows = []
    for name, (plant, band, offset, amplitude) in STAGE_TABLE.items():
        if (args.only and name != args.only) or (name == "duhem" and SHARED is None):
            continue
        rows.append(run_stage(ws, name, plant, band, offset, amplitude, name, 30))
        if args.emulated:
            rows.append(emulated(ws, name, plant, offset, amplitude))
        print(table(rows[-2 if args.emulated else -1:]), flush=True)
    print(table(rows))


if __name__ == "__main__":
    main()
