"""``workbench trial``: run a controller in closed loop on a plant and log the trial (MCAP).

The loop runs as fast as possible on a simulator (``--realtime`` paces it at wall-clock
speed, overruns counted). The log holds reference, measurement, command and the controller's
internals; it starts at rest, ramps the reference to its first value over ``--settle``
seconds, and the metrics score the tracking phase after it.
"""

from __future__ import annotations

import argparse
import secrets
from pathlib import Path

from workbench.cli.acquire import excitation_from
from workbench.cli.common import (LiveView, Progress, add_plant_options, add_viewer_option,
                                  band, finite_float, plant_spec, positive_float, print_json,
                                  seed, settle_seconds, workspace)
from workbench.config import parse_assignments
from workbench.control.base import MODEL_OPTIONS

EPILOG = """references (levels in the displacement unit, um):
  sine --frequency --amplitude --offset     triangle --frequency     step --target (or
  --offset/--amplitude/--delay)     staircase --levels     mixed-sines --band --components
  multisine, chirp, sawtooth, aprbs as in `workbench acquire`;  file:PATH.csv (columns
  reference and optionally t_s).  Without --amplitude/--offset a shape fills the model's
  training range; a reference beyond it is clipped, with a warning.

controllers:
  pid     auto-tuned by minimising the IAE on a twin of the plant (another noise seed),
          for this reference; --set kp=… ki=… kd=… skips the tuning
  nmpc    NMPC solved by Levenberg–Marquardt (001_… Algorithm 2); --model (narmax);
          --set n1= n2= nu= rho= max_iter= eps= lam0=
  dlmpc   dynamic-linearised NN MPC (004_… eq. 4–6); --model (narmax); --set ny= rho=
  feedforward  open-loop inverse model (003_…'s u_ann alone); --model (gru --inverse)
  iftsmc  GRU feedforward + integral fast terminal sliding mode (003_… eq. 4–19);
          --model (gru --inverse); IAE-tuned on a twin; --set tune=false alpha= lam= K=
          beta= p= q= feedforward=false equivalent=false
  nmpc-multistep  delay-robust multi-step NMPC with EKF fusion (000_…); --model
          (multistep); --set b= gc= ekf=false interpolate=false mfnn2=models/NAME c_q= c_r1=
          c_r2= a= b_s= n_r= max_stale= max_iter=
  passd   stick–slip positioning (004_…): sawtooth steps, then sub-steps; tracks the
          end-effector (--reference step --target 30); --model (inverse) for F⁻¹,
          --set pea_model=models/NAME for its DL-MPC, step_hz= high_v= substep_um_per_s=

example (001_…'s 10 Hz test):
  workbench trial --plant p753 --controller nmpc --model models/m --reference sine \\
      --frequency 10 --amplitude 4 --offset 4 --duration 2 --rate 10000 --out runs/nmpc10.mcap"""


def add(sub, parents) -> None:
    p = sub.add_parser("trial", help="run a controller in closed loop and log the trial",
                       description=__doc__, epilog=EPILOG, parents=parents,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    add_plant_options(p)
    add_controller_options(p)
    add_reference_options(p)
    p.add_argument("--duration", type=positive_float, default=2.0, metavar="S",
                   help="seconds of tracking (default: %(default)s)")
    p.add_argument("--settle", type=settle_seconds, default=0.2, metavar="S",
                   help="ramp the reference from rest to its first value and hold, S seconds "
                        "before the tracking phase (default: %(default)s)")
    p.add_argument("--seed", type=seed, metavar="N", help="the simulator's noise seed "
                   "(random and recorded when omitted)")
    p.add_argument("--out", type=Path, required=True, metavar="FILE.mcap",
                   help="the trial log")
    p.add_argument("--force", action="store_true", help="replace an existing --out")
    p.add_argument("--realtime", action="store_true", help="pace the loop at wall-clock speed")
    p.add_argument("--divergence", type=positive_float, metavar="UM",
                   help="stop safely when |r − y| stays above this for 5 ms (default: the "
                        "reference's span + 1 um)")
    p.add_argument("--json", action="store_true", help="print the summary and metrics as JSON")
    p.add_argument("--backend", choices=("numba", "c"), default="numba",
                   help="c: the controller (nmpc, dlmpc, pid) exported to C and compiled now "
                        "(docs/export.md); default: %(default)s")
    add_viewer_option(p)
    p.declare(reads=("model", "reference"), writes=("out",), set_models=MODEL_OPTIONS)
    p.set_defaults(run=run)


def model_paths(options: dict, ws) -> dict:
    """``options`` with the model folders a controller names resolved in the workspace."""
    return {k: str(ws.input(v)) if k in MODEL_OPTIONS and isinstance(v, str) and v else v
            for k, v in options.items()}


def controller_options(args, ws) -> dict:
    return model_paths(parse_assignments(args.set, option="--set"), ws)


def add_controller_options(p) -> None:
    p.add_argument("--controller", required=True, metavar="NAME",
                   help="pid, nmpc, dlmpc or feedforward (see below)")
    p.add_argument("--model", type=Path, metavar="models/NAME",
                   help="identified model the controller predicts with")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="controller option (repeatable), e.g. --set rho=0.1")


def add_reference_options(p) -> None:
    g = p.add_argument_group("reference")
    g.add_argument("--reference", default="sine", metavar="KIND",
                   help="sine, triangle, step, staircase, mixed-sines, … or file:PATH.csv "
                        "(default: %(default)s)")
    g.add_argument("--amplitude", type=finite_float, metavar="UM",
                   help="peak deviation from --offset, um (default: fills the model's range)")
    g.add_argument("--offset", type=finite_float, metavar="UM",
                   help="centre of the reference, um (default: the model's range's middle)")
    g.add_argument("--target", type=finite_float, metavar="UM", help="step: the final position")
    g.add_argument("--frequency", type=positive_float, metavar="HZ",
                   help="sine, triangle: frequency in Hz")
    g.add_argument("--phase", type=finite_float, metavar="DEG",
                   help="sine: phase in degrees (default -90: starts at the minimum)")
    g.add_argument("--band", type=band, metavar="LO:HI",
                   help="mixed-sines, multisine, chirp: frequency band in Hz")
    g.add_argument("--delay", type=finite_float, metavar="S",
                   help="step: seconds before the step")
    g.add_argument("--levels", type=int, metavar="N",
                   help="staircase: levels up (then down)")
    g.add_argument("--components", type=int, metavar="N",
                   help="mixed-sines: number of random sines")
    for flag in ("rms", "periods", "sweep", "rise", "hold", "max_hold"):
        p.set_defaults(**{flag: None})


def reference_from(args):
    from workbench.references import KINDS, ReferenceSpec

    if args.reference.startswith("file:"):
        given = [f for f in ("amplitude", "offset", "frequency", "band", "levels")
                 if getattr(args, f) is not None]
        return ReferenceSpec.parse(args.reference, {f: getattr(args, f) for f in given})
    if args.reference not in KINDS:
        ReferenceSpec.parse(args.reference, {})  # refuses it, listing the kinds
    shape = excitation_from(argparse.Namespace(**{**vars(args), "excitation": args.reference}))
    params = {k: v for k, v in vars(shape).items() if v is not None}
    return ReferenceSpec.parse(args.reference, params, args.target)


def run(args) -> int:
    from workbench.composition.controllers import entry
    from workbench.composition.request import TrialRequest
    from workbench.trials import run_trial

    ws = workspace(args)
    trial_seed = args.seed if args.seed is not None else secrets.randbelow(2**31)
    tracks = entry(args.controller).tracks
    request = TrialRequest(
        plant=plant_spec(args), controller=args.controller, out=ws.output(args.out),
        reference=reference_from(args), duration_s=args.duration,
        model=ws.input(args.model) if args.model else None,
        options=controller_options(args, ws), settle_s=args.settle, seed=trial_seed,
        realtime=args.realtime, force=args.force, divergence_um=args.divergence,
        backend=args.backend)
    bar = Progress(f"trial {args.controller}")
    live = LiveView(args, name=f"trial {args.controller} on {args.plant} → {args.out}",
                    session={"kind": "trial", "plant": {"spec": args.plant, "name": args.plant},
                             "controller": {"controller": args.controller}, "tracks": tracks,
                             "reference": {"kind": args.reference}, "seed": trial_seed,
                             "rate_hz": args.rate})
    try:
        summary = run_trial(request, resolve=ws.input, on_progress=bar,
                            on_block=live if live.on else None)
    finally:
        bar.close()
        live.close()
    report(summary, args.json)
    return 0 if summary.status == "completed" else 3


def report(summary, as_json: bool) -> None:
    s = summary
    if as_json:
        print_json({**s.as_dict(), **s.metrics})
        return
    m = s.metrics
    print(f"trial {s.controller['controller']} -> {s.path}  [{s.status}]"
          + (f": {s.reason}" if s.reason else ""))
    print(f"  tracking      {s.tracking_samples} samples at {s.rate_hz:g} Hz, "
          f"{s.elapsed_s:.2f} s wall clock")
    print(f"  measured      RMS {m['rmse']:.4g}  MAE {m['mae']:.4g}  MAX {m['max']:.4g} um  "
          f"IAE {m['iae']:.4g} um·s  RRMSE {m['rrmse']:.3g} %")
    if s.metrics_true:
        t = s.metrics_true
        print(f"  true          RMS {t['rmse']:.4g}  MAE {t['mae']:.4g}  MAX {t['max']:.4g} um  "
              f"IAE {t['iae']:.4g} um·s (the simulator's stage position against r(t))")
    lat = s.reading_latency
    if lat:
        print(f"  latency       readings {lat['s'] * 1e6:.4g} us late ({lat['source']}: "
              f"{lat['detail']}); measured = each reading against r at the instant it measured")
    if s.compute_us:
        c = s.compute_us
        print(f"  step time     p50 {c['p50']:.1f} us, p99 {c['p99']:.1f} us, max "
              f"{c['max']:.1f} us" + (f"; {s.overruns} deadline overruns" if s.overruns else ""))
    tuning = s.controller.get("tuning")
    if tuning:
        how = tuning.get("method") or (f"IAE {tuning['iae']:.4g} over {tuning['evaluations']} "
                                       "runs on a twin")
        if "kp" in tuning:
            gains = (f"kp {tuning['kp']:.4g} V/um, ki {tuning['ki']:.4g} V/(um·s), "
                     f"kd {tuning['kd']:.3g} V·s/um")
        else:
            skip = {"iae", "evaluations", "method", "start", "static_gain_um_per_v"}
            gains = ", ".join(f"{k} {v:.4g}" for k, v in tuning.items()
                              if k not in skip and isinstance(v, (int, float)))
        print(f"  tuned         {gains} ({how})")
        margins = tuning.get("margins")
        if margins:
            print(f"  margins       gain {margins['gain_margin']:.3g}, phase "
                  f"{margins['phase_margin_deg']:.3g}°, crossover {margins['crossover_hz']:.4g} "
                  f"Hz on the linearised twin; stable on {len(tuning['members'])} members")
        check = tuning.get("verified")
        if check:
            print(f"  verified      on the device: {len(check['attempts'])} attempt(s), passed "
                  f"at ×{check['attempts'][-1]['scale']:g} of the tuned gains")
    print(f"  inspect       workbench metrics {s.path}")
