"""``workbench metrics``: tracking errors of trial logs (MAE, RMSE, MAX, IAE, mean IAE, RRMSE).

Scored over each log's tracking phase (after the settling ramp), against the measured
displacement — what the rig reports, each reading compared with the reference at the instant it
measured (the session's ``reading_latency``) — and, for simulators, against the true
displacement at t.
"""

from __future__ import annotations

from pathlib import Path

from workbench.cli.common import print_json, workspace
from workbench.pipeline.recipe_model import ARGS


def add(sub, parents) -> None:
    p = sub.add_parser("metrics", help="tracking errors of trial logs", description=__doc__,
                       parents=parents)
    p.add_argument("logs", nargs="+", type=Path, metavar="LOG.mcap", help="trial logs")
    p.add_argument("--json", action="store_true", help="print the metrics as JSON")
    p.declare(reads=(ARGS,))
    p.set_defaults(run=run)


def log_metrics(path: Path) -> dict:
    import numpy as np

    from workbench.errors import LogFormatError
    from workbench.logs import read_log
    from workbench.metrics import reference_at_readings, tracking

    log = read_log(path)
    session = log.session
    frame = log.frame()
    if session.get("kind") != "trial" or "reference" not in frame.columns:
        raise LogFormatError(f"{path} is not a trial log (no reference channel); "
                             "`workbench trial` writes those")
    t = frame["t_ns"].to_numpy()
    lo, hi = log.phases["tracking"]
    sel = (t >= lo) & (t <= hi)
    full = frame["reference"].to_numpy()
    ref = full[sel]
    ok = np.isfinite(ref)
    rate = float(session["rate_hz"])
    tracked = session.get("tracks", "displacement")  # the end-effector, for stick–slip
    latency = _latency_periods(session, path)
    aimed = reference_at_readings(np.where(np.isfinite(full), full, 0.0), latency)[sel]
    out = {"log": str(path), "controller": session.get("controller", {}).get("controller"),
           "tracks": tracked, "latency_periods": latency,
           **tracking(aimed[ok], frame[tracked].to_numpy()[sel][ok], rate)}
    if f"true_{tracked}" in frame.columns:
        out["true"] = tracking(ref[ok], frame[f"true_{tracked}"].to_numpy()[sel][ok], rate)
    out["status"] = log.end.get("status") if log.end else "unfinished"
    return out


def _latency_periods(session: dict, path: Path) -> float:
    """The readings' latency the trial recorded, in periods (0 for a log from before)."""
    import math

    from workbench.errors import LogFormatError

    record = session.get("reading_latency") or {}
    value = record.get("periods", 0.0) if isinstance(record, dict) else 0.0
    if not (isinstance(value, (int, float)) and math.isfinite(value) and 0 <= value < 1e4):
        raise LogFormatError(f"{path}: its session's reading_latency.periods = {value!r} is not "
                             "a latency; the log is damaged")
    return float(value)


def run(args) -> int:
    ws = workspace(args)
    rows = [log_metrics(ws.input(p)) for p in args.logs]
    if args.json:
        print_json(rows[0] if len(rows) == 1 else rows)
        return 0
    print(f"  {'log':<32} {'controller':<14} {'MAE':>10} {'RMSE':>10} {'MAX':>10} "
          f"{'IAE um·s':>10} {'RRMSE %':>8} {'final':>10} {'true RMSE':>10}")
    for r in rows:
        true = f"{r['true']['rmse']:>10.4g}" if "true" in r else f"{'—':>10}"
        print(f"  {Path(r['log']).name[:32]:<32} {str(r['controller'])[:14]:<14} "
              f"{r['mae']:>10.4g} {r['rmse']:>10.4g} {r['max']:>10.4g} {r['iae']:>10.4g} "
              f"{r['rrmse']:>8.3g} {r['final_error']:>10.3g} {true}")
    print("  (measured: each reading against the reference at the instant it measured; true: "
          "the simulator's stage position against r(t))")
    return 0
