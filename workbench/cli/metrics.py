"""``workbench metrics``: tracking errors of trial logs (MAE, RMSE, MAX, IAE, mean IAE, RRMSE).

Scored over each log's tracking phase (after the settling ramp), against the measured
displacement — what the rig reports — and, for simulators, against the true displacement.
"""

from __future__ import annotations

from pathlib import Path

from workbench.cli.common import print_json, workspace
from workbench.pipeline.recipe import ARGS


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
    from workbench.metrics import tracking

    log = read_log(path)
    session = log.session
    frame = log.frame()
    if session.get("kind") != "trial" or "reference" not in frame.columns:
        raise LogFormatError(f"{path} is not a trial log (no reference channel); "
                             "`workbench trial` writes those")
    t = frame["t_ns"].to_numpy()
    lo, hi = session["phases_ns"]["tracking"]
    sel = (t >= lo) & (t <= hi)
    ref = frame["reference"].to_numpy()[sel]
    ok = np.isfinite(ref)
    rate = float(session["rate_hz"])
    tracked = session.get("tracks", "displacement")  # the end-effector, for stick–slip
    out = {"log": str(path), "controller": session.get("controller", {}).get("controller"),
           "tracks": tracked, **tracking(ref[ok], frame[tracked].to_numpy()[sel][ok], rate)}
    if f"true_{tracked}" in frame.columns:
        out["true"] = tracking(ref[ok], frame[f"true_{tracked}"].to_numpy()[sel][ok], rate)
    out["status"] = log.end.get("status") if log.end else "unfinished"
    return out


def run(args) -> int:
    ws = workspace(args)
    rows = [log_metrics(ws.input(p)) for p in args.logs]
    if args.json:
        print_json(rows[0] if len(rows) == 1 else rows)
        return 0
    print(f"  {'log':<32} {'controller':<14} {'MAE':>10} {'RMSE':>10} {'MAX':>10} "
          f"{'IAE um·s':>10} {'RRMSE %':>8} {'final':>10}")
    for r in rows:
        print(f"  {Path(r['log']).name[:32]:<32} {str(r['controller'])[:14]:<14} "
              f"{r['mae']:>10.4g} {r['rmse']:>10.4g} {r['max']:>10.4g} {r['iae']:>10.4g} "
              f"{r['rrmse']:>8.3g} {r['final_error']:>10.3g}")
    return 0
