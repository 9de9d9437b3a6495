"""``workbench acquire``: excite a plant with a signal and log the session to MCAP."""

from __future__ import annotations

import argparse
import dataclasses
import secrets
from pathlib import Path

from workbench.cli.common import (LiveView, Progress, add_plant_options, add_viewer_option,
                                  band, finite_float, positive_float, print_json, seed,
                                  settle_seconds, workspace)
from workbench.config import parse_assignments
from workbench.errors import ConfigError
from workbench.excitation import EXCITATIONS, Dithered, make_excitation

# command-line flag -> excitation field
FLAGS = {"amplitude": "amplitude", "offset": "offset", "frequency": "frequency_hz",
         "phase": "phase_deg", "band": "band_hz", "rms": "rms", "periods": "periods",
         "sweep": "sweep", "rise": "rise", "delay": "delay_s", "levels": "levels",
         "hold": "hold_s", "max_hold": "max_hold_s", "components": "components"}

EPILOG = """excitations (defaults fill the plant's command range, 5 % clear at each end):
  sine         --frequency, --phase (deg, default -90: starts at the minimum)
  multisine    random-phase, flat spectrum: --band LO:HI, --rms or --amplitude, --periods
  chirp        --band F0:F1, --sweep linear|log
  triangle     --frequency                 sawtooth   --frequency, --rise (fraction rising)
  step         --offset (before), --amplitude (height), --delay
  staircase    --levels (up then down)     aprbs      --hold, --max-hold (random hold times)
  mixed-sines  random sines of 000_…: --band (default 0.5:5), --components
  all take --amplitude (peak deviation, V), --offset (V) and --dither (V).

example:
  workbench acquire --plant p753 --excitation multisine --band 1:200 --duration 10 \\
      --rate 10000 --seed 1 --out runs/ms.mcap"""


def add(sub, parents) -> None:
    p = sub.add_parser("acquire", help="excite a plant and log the session (MCAP)",
                       description=__doc__, epilog=EPILOG, parents=parents,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    add_plant_options(p)
    p.add_argument("--excitation", default="multisine", choices=list(EXCITATIONS),
                   help="input signal (default: %(default)s)")
    p.add_argument("--duration", type=positive_float, default=10.0, metavar="S",
                   help="seconds of excitation to log (default: %(default)s)")
    p.add_argument("--seed", type=seed, metavar="N",
                   help="seeds the excitation and the simulator's noise; random (and recorded) "
                        "when omitted")
    p.add_argument("--out", type=Path, required=True, metavar="FILE.mcap", help="session log")
    p.add_argument("--force", action="store_true", help="replace an existing --out")
    p.add_argument("--realtime", action="store_true",
                   help="pace a simulator at wall-clock speed, as a real rig runs")
    p.add_argument("--settle", type=settle_seconds, default=1.0, metavar="S",
                   help="after the rest state, ramp smoothly to the first command and hold it, "
                        "S seconds in all, before the excitation; logged, so every log starts "
                        "at rest (default: %(default)s)")
    p.add_argument("--device-paced", action="store_true",
                   help="a controller (gcs:PORT) plays the excitation on its wave generator at "
                        "its servo rate divided down to --rate (default: a tenth), and its data "
                        "recorder records it; the host only uploads and downloads")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    add_viewer_option(p)
    g = p.add_argument_group("excitation parameters")
    g.add_argument("--amplitude", type=finite_float, metavar="V",
                   help="peak deviation from --offset, V (default: fills the command range)")
    g.add_argument("--offset", type=finite_float, metavar="V",
                   help="centre of the signal, V (default: the middle of the command range)")
    g.add_argument("--frequency", type=positive_float, metavar="HZ",
                   help="sine, triangle, sawtooth: frequency in Hz")
    g.add_argument("--phase", type=finite_float, metavar="DEG",
                   help="sine: phase in degrees (default -90: starts at the minimum)")
    g.add_argument("--band", type=band, metavar="LO:HI",
                   help="multisine, chirp, mixed-sines: frequency band in Hz")
    g.add_argument("--rms", type=positive_float, metavar="V",
                   help="multisine: RMS in V instead of --amplitude")
    g.add_argument("--periods", type=int, metavar="N",
                   help="multisine: periods in --duration")
    g.add_argument("--sweep", choices=["linear", "log"], help="chirp: frequency sweep law")
    g.add_argument("--rise", type=finite_float, metavar="FRACTION",
                   help="sawtooth: fraction of a period spent rising")
    g.add_argument("--delay", type=finite_float, metavar="S",
                   help="step: seconds before the step")
    g.add_argument("--levels", type=int, metavar="N",
                   help="staircase: levels up (then down)")
    g.add_argument("--hold", type=positive_float, metavar="S",
                   help="aprbs: shortest hold in s")
    g.add_argument("--max-hold", type=positive_float, metavar="S",
                   help="aprbs: longest hold in s")
    g.add_argument("--components", type=int, metavar="N",
                   help="mixed-sines: number of random sines")
    g.add_argument("--dither", type=positive_float, metavar="V",
                   help="any excitation: add a random offset, uniform in ±V, to every sample "
                        "(its own seeded stream), so the record holds the period-to-period "
                        "alternation a smooth signal lacks; a model for predictive control "
                        "should have seen it (docs/control.md). A default amplitude leaves "
                        "the dither room")
    p.declare(writes=("out",))
    p.set_defaults(run=run)


def excitation_from(args) -> object:
    given = {field: getattr(args, flag) for flag, field in FLAGS.items()
             if getattr(args, flag) is not None}
    cls = EXCITATIONS[args.excitation]
    accepted = {f.name for f in dataclasses.fields(cls)}
    wrong = [flag for flag, field in FLAGS.items() if field in given and field not in accepted]
    if wrong:
        takes = [f"--{flag.replace('_', '-')}" for flag, field in FLAGS.items()
                 if field in accepted]
        raise ConfigError(f"{', '.join('--' + w.replace('_', '-') for w in wrong)} does not "
                          f"apply to --excitation {args.excitation}; it takes {', '.join(takes)}")
    signal = make_excitation(args.excitation, **given)
    dither = getattr(args, "dither", None)  # `trial` shapes its reference here, with no dither
    return signal if dither is None else Dithered(base=signal, dither=dither)


def run(args) -> int:
    from workbench.acquisition import AcquisitionConfig, acquire  # heavy: numba, mcap, polars

    config = AcquisitionConfig(
        plant=args.plant, plant_args=parse_assignments(args.plant_arg, option="--plant-arg"),
        rate_hz=args.rate, excitation=excitation_from(args), duration_s=args.duration,
        seed=args.seed if args.seed is not None else secrets.randbelow(2**31),
        out=workspace(args).output(args.out), realtime=args.realtime, force=args.force,
        settle_s=args.settle, device_paced=args.device_paced)
    bar = Progress(f"acquire {args.plant}")
    live = LiveView(args, name=f"acquire {args.plant} → {args.out}", session={
        "kind": "acquisition", "plant": {"spec": args.plant, "name": args.plant},
        "excitation": config.excitation.describe(), "seed": config.seed, "rate_hz": args.rate})

    def on_block(block, done, total):
        bar(done, total)
        if live.on:
            live(block)

    try:
        summary = acquire(config, on_block=on_block)
    finally:
        bar.close()
        live.close()
    if args.json:
        print_json(summary.as_dict() | {"seed": config.seed})
        return 0
    s = summary
    print(f"acquired {s.path}")
    print(f"  plant         {args.plant}, {s.rate_hz:g} Hz control")
    dither = f", dither ±{args.dither:g} V" if args.dither is not None else ""
    print(f"  excitation    {args.excitation}{dither}, seed {config.seed}")
    print(f"  samples       {s.samples}: rest, {args.settle:g} s settling, {s.excitation_samples} "
          f"of excitation ({s.duration_s:.3f} s); {s.elapsed_s:.2f} s "
          f"({s.samples / max(s.elapsed_s, 1e-9) / 1e3:.0f} k samples/s)")
    print(f"  command       {s.command_range_v[0]:.3f} … {s.command_range_v[1]:.3f} V "
          f"(clipped {s.clipped}, slew-limited {s.slew_limited})")
    print(f"  displacement  {s.displacement_range_um[0]:.4f} … {s.displacement_range_um[1]:.4f} um")
    if s.pacing:
        print(f"  pacing        {s.pacing['overruns']} overruns, worst {s.pacing['worst_late_ms']:.2f} ms late")
    print(f"  file          {s.file_bytes / 1e6:.2f} MB — inspect: workbench logs info {s.path}")
    return 0
