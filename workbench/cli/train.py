"""``workbench train``: identify a model on a dataset version; the artifact goes to --out."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from workbench.cli.common import (add_viewer_option, positive_float, print_json, progress, seed,
                                  workspace)

FAMILY_HELP = """families:
  narmax  NARMAX MLP (001_ eq. 3-6): tanh hidden layer, linear output; LM one-step then
          simulation-error training; default form 'hysteretic' with an output creep bank
          (--form paper --creep none is the paper's network exactly)
  arx     linear ARX baseline (least squares)
  multistep  000_ eq. 2, 4: one pass predicts y(k+1..k+np) from presumed future commands
  cascade hysteresis submodel (fixed-frequency --hysteresis-dataset) feeding a dynamic
          submodel (varied-frequency --dataset), 001_ 2
  gru     GRU layer + fully connected + regression output (003_ 2.5); --inverse for the
          displacement -> command feedforward model
  inverse end-effector motion estimator F and its inverse trained through F (004_ eq. 9-13);
          the dataset needs an end_effector channel (passd)
  feedforward  MFNN2 of 000_: reference and histories -> initial command

examples:
  workbench train narmax --dataset p753id@v1 --out models/narmax
  workbench train arx --dataset p753id@v1 --out models/arx --na 3 --nb 2
  workbench train gru --inverse --dataset pk@v1 --out models/gru"""


def add(sub, parents) -> None:
    p = sub.add_parser("train", help="identify a model family on a dataset version",
                       description=__doc__, epilog=FAMILY_HELP, parents=parents,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("family", choices=["narmax", "multistep", "cascade", "gru", "inverse",
                                      "feedforward", "arx"])
    p.add_argument("--dataset", required=True, metavar="NAME[@vN]")
    p.add_argument("--out", type=Path, required=True, metavar="models/NAME")
    p.add_argument("--seed", type=seed, default=0)
    p.add_argument("--force", action="store_true", help="replace an existing --out")
    p.add_argument("--json", action="store_true", help="print the training summary as JSON")
    g = p.add_argument_group("model")
    g.add_argument("--na", type=int, help="output lags")
    g.add_argument("--nb", type=int, help="input lags (nb + 1 input terms)")
    g.add_argument("--nk", type=int, help="input delay")
    g.add_argument("--hidden", type=int, help="hidden neurons / GRU units")
    g.add_argument("--form", choices=["hysteretic", "increment", "paper"],
                   help="NARMAX regressor form")
    g.add_argument("--creep", metavar="TAU,…|none",
                   help="NARMAX output creep bank time constants in s (default 0.1,1,10)")
    g.add_argument("--inverse", action="store_true", default=None,
                   help="GRU: displacement -> command")
    g.add_argument("--horizon", type=int, help="multistep: predicted steps np (000_: 3)")
    g.add_argument("--ny", type=int, help="feedforward: displacement lags")
    g.add_argument("--nu", type=int, help="feedforward: command lags")
    g.add_argument("--hysteresis-dataset", metavar="NAME[@vN]",
                   help="cascade: fixed-frequency data for the hysteresis submodel")
    t = p.add_argument_group("training")
    t.add_argument("--algorithm", choices=["lm", "adam"], help="NARMAX solver (default lm)")
    t.add_argument("--loss", choices=["simulation", "one-step"],
                   help="NARMAX: simulation error after the one-step start (default) or only one-step")
    t.add_argument("--windows", metavar="N,N,…", help="NARMAX simulation windows in samples")
    t.add_argument("--max-iter", type=int)
    t.add_argument("--patience", type=int)
    t.add_argument("--lr", type=positive_float)
    t.add_argument("--l2", type=float, help="L2 weight penalty (000_ eq. 6)")
    t.add_argument("--window", type=int, help="GRU / Adam window length in samples")
    t.add_argument("--burn-in", type=int, help="GRU burn-in samples per window")
    t.add_argument("--batch", type=int)
    add_viewer_option(p)
    p.declare(datasets=("dataset", "hysteresis-dataset"), writes=("out",))
    p.set_defaults(run=run)


def options(args) -> dict:
    out = {}
    for name in ("na", "nb", "nk", "hidden", "form", "inverse", "algorithm", "loss", "max_iter",
                 "patience", "lr", "l2", "window", "burn_in", "batch", "horizon", "ny", "nu",
                 "hysteresis_dataset"):
        value = getattr(args, name)
        if value is not None:
            out[name] = value
    if args.creep is not None:
        out["creep_taus_s"] = () if args.creep == "none" else tuple(
            float(t) for t in args.creep.split(","))
    if args.windows is not None:
        out["windows"] = tuple(int(w) for w in args.windows.split(",") if w)
    return out


def run(args) -> int:
    from workbench.training.run import TrainConfig, train

    rec = sink = None
    if args.viewer != "off":
        from workbench.viz import blueprints, stream
        from workbench.viz.model import TrainingSink

        spec = stream.ViewerSpec.parse(args.viewer)
        if spec.mode == "save":
            spec = stream.ViewerSpec("save", str(workspace(args).output(spec.target)))
        rec = stream.open_stream(spec, name=f"train {args.family} → {args.out}",
                                 blueprint=blueprints.training(), bind=args.bind)
        sink = TrainingSink(rec)
    bar = progress(0, f"train {args.family}", unit="it")

    def report(stage, it, train_rmse, val):
        bar.set_description(f"train {args.family} [{stage}]")
        bar.set_postfix(train=f"{train_rmse:.4g}", val=f"{val:.4g}")
        bar.update(1)
        if sink is not None:
            sink(stage, it, train_rmse, val)

    try:
        result = train(TrainConfig(args.family, args.dataset, args.out, options(args), args.seed,
                                   args.force), workspace(args), progress=report)
    finally:
        bar.close()
        if rec is not None:
            stream.close(rec)
    rep = result["report"]
    if args.json:
        print_json(result)
    else:
        print(f"trained {args.family} on {result['dataset']} in {rep['seconds']:.1f} s -> "
              f"{result['out']}")
        for stage in rep.get("stages", []):
            print(f"  {stage['stage']:<18} {stage['iterations']:>4} it, train RMSE "
                  f"{stage['train_rmse']:.4g}, validation {stage['val_free_run_rmse']:.4g} "
                  f"({stage['reason']})")
        if "best_val" in rep:
            print(f"  validation RMSE {rep['best_val']:.4g} at iteration {rep['best_iteration']} "
                  f"({rep['reason']})")
        if result.get("latency"):
            lat = result["latency"]
            print(f"  reading latency {lat['s'] * 1e3:.4g} ms, {lat['source']}: {lat['detail']}")
        print(f"  evaluate: workbench evaluate {args.out} --log FILE.mcap")
    if rep.get("diverged"):
        print(f"error: {rep['diverged']}", file=sys.stderr)
        return 1
    return 0
