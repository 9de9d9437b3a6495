"""``workbench train``: identify a model on a dataset version; the artifact goes to --out."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from workbench.cli.common import (add_viewer_option, count, nonnegative_float, positive_float,
                                  print_json, progress, seed, workspace)
from workbench.errors import ConfigError

FAMILY_HELP = """families:
  narmax  NARMAX MLP (001_ eq. 3-6): tanh hidden layer, linear output; LM one-step then
          simulation-error training; default form 'hysteretic' with an output creep bank
          (--form paper --creep none is the paper's network exactly)
  arx     linear ARX baseline (least squares)
  ss      state-space neural model, subspace-encoder method (Beintema, Tóth & Schoukens 2021,
          2023): encoder of the past --na outputs and --nb inputs -> state (--nx), tanh MLP
          state transition with a linear bypass, output map; truncated simulation loss over
          --sections-step sections; stops on the validation free run or --time-budget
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
  workbench train ss --dataset bw@v1 --out models/ss
  workbench train gru --inverse --dataset pk@v1 --out models/gru"""


def add(sub, parents) -> None:
    p = sub.add_parser("train", help="identify a model family on a dataset version",
                       description=__doc__, epilog=FAMILY_HELP, parents=parents,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("family", choices=["narmax", "ss", "multistep", "cascade", "gru", "inverse",
                                      "feedforward", "arx"],
                   help="the model family (see below)")
    p.add_argument("--dataset", required=True, metavar="NAME[@vN]",
                   help="the dataset version to train on (NAME: its latest)")
    p.add_argument("--out", type=Path, required=True, metavar="models/NAME",
                   help="the model folder to write")
    p.add_argument("--seed", type=seed, default=0,
                   help="initial weights and batches (default: %(default)s)")
    p.add_argument("--force", action="store_true", help="replace an existing --out")
    p.add_argument("--json", action="store_true", help="print the training summary as JSON")
    g = p.add_argument_group("model")
    g.add_argument("--na", type=count(0), help="output lags")
    g.add_argument("--nb", type=count(0), help="input lags (nb + 1 input terms)")
    g.add_argument("--nk", type=count(0), help="input delay")
    g.add_argument("--nx", type=count(1), help="ss: state dimension (default 4)")
    g.add_argument("--encoder-hidden", type=count(1),
                   help="ss: encoder hidden neurons (default 32)")
    g.add_argument("--output-hidden", type=count(0),
                   help="ss: output map hidden neurons (default 16; 0 is a linear map)")
    g.add_argument("--hidden", type=count(1), help="hidden neurons / GRU units")
    g.add_argument("--form", choices=["hysteretic", "increment", "paper"],
                   help="NARMAX regressor form")
    g.add_argument("--creep", metavar="TAU,…|none",
                   help="NARMAX output creep bank time constants in s (default 0.1,1,10)")
    g.add_argument("--inverse", action="store_true", default=None,
                   help="GRU: displacement -> command")
    g.add_argument("--horizon", type=count(1), help="multistep: predicted steps np (000_: 3)")
    g.add_argument("--ny", type=count(0), help="feedforward: displacement lags")
    g.add_argument("--nu", type=count(0), help="feedforward: command lags")
    g.add_argument("--hysteresis-dataset", metavar="NAME[@vN]",
                   help="cascade: fixed-frequency data for the hysteresis submodel")
    t = p.add_argument_group("training")
    t.add_argument("--algorithm", choices=["lm", "adam", "lbfgs"],
                   help="NARMAX: lm (default) or adam; ss: lbfgs (default) or adam")
    t.add_argument("--loss", choices=["simulation", "one-step"],
                   help="training criterion where the family has a choice (narmax, cascade, "
                        "inverse: simulation after a one-step start, the default, or one-step "
                        "only); the others name the one they train on, or refuse with why")
    t.add_argument("--windows", metavar="N,N,…", help="NARMAX simulation windows in samples")
    t.add_argument("--max-iter", type=count(1), help="iterations (per stage); ≥ 1")
    t.add_argument("--patience", type=count(1),
                   help="iterations without a better validation score before a stage stops "
                        "(default: the family's, e.g. 15 for narmax; ss: validation checks "
                        "over which its best free run must gain 0.5 %%)")
    t.add_argument("--lr", type=positive_float,
                   help="Adam learning rate (default: the family's)")
    t.add_argument("--l2", type=nonnegative_float, help="L2 weight penalty (000_ eq. 6)")
    t.add_argument("--window", type=count(1), help="GRU / Adam window length in samples")
    t.add_argument("--burn-in", type=count(0), help="GRU burn-in samples per window")
    t.add_argument("--batch", type=count(1),
                   help="Adam: windows per batch (default: the family's, 64 for narmax)")
    t.add_argument("--sections", type=count(1),
                   help="ss: steps per truncated-simulation section T (default 100)")
    t.add_argument("--stride", type=count(1),
                   help="ss (lbfgs): a section starts every N samples (default T: back to "
                        "back)")
    t.add_argument("--time-budget", type=positive_float, metavar="S",
                   help="ss: wall-clock training budget in s; the best model so far is kept "
                        "(default 420)")
    s = p.add_argument_group("model selection")
    s.add_argument("--search", type=count(1), metavar="N",
                   help="train N candidates (the defaults, then random points of the family's "
                        "grid of size, lags and regularisation), keep the best validation free "
                        "run, report every candidate; needs --search-budget")
    s.add_argument("--search-budget", type=positive_float, metavar="S",
                   help="wall-clock bound on the whole search in s")
    add_viewer_option(p)
    p.declare(datasets=("dataset", "hysteresis-dataset"), writes=("out",))
    p.set_defaults(run=run)


def options(args) -> dict:
    out = {}
    for name in ("na", "nb", "nk", "hidden", "form", "inverse", "algorithm", "loss", "max_iter",
                 "patience", "lr", "l2", "window", "burn_in", "batch", "horizon", "ny", "nu",
                 "hysteresis_dataset", "nx", "sections", "encoder_hidden", "output_hidden",
                 "stride"):
        value = getattr(args, name)
        if value is not None:
            out[name] = value
    if args.time_budget is not None:
        out["time_budget_s"] = args.time_budget
    if args.creep is not None:
        out["creep_taus_s"] = () if args.creep == "none" else _numbers(args.creep, "--creep",
                                                                       float)
    if args.windows is not None:
        out["windows"] = _numbers(args.windows, "--windows", int)
    return out


def _print_search(search) -> None:
    if not search:
        return
    print(f"  search: {len(search['candidates'])} candidates in {search['seconds']:.0f} s "
          f"(budget {search['budget_s']:g} s); validation free-run RMSE:")
    for i, c in enumerate(search["candidates"]):
        opts = " ".join(f"--{k.replace('_', '-')} {v}" for k, v in c["options"].items()) or \
            "(defaults)"
        score = f"{c['val_free_run_rmse']:.4g}" if "val_free_run_rmse" in c else c["status"]
        mark = " <- kept" if i == search["best"] else ""
        print(f"    {i}: {score:<12} {opts}{mark}")


def _search(args):
    if args.search is None and args.search_budget is None:
        return None
    from workbench.training.search import SearchConfig

    if args.search is None:
        raise ConfigError("--search-budget needs --search N (the number of candidates)")
    return SearchConfig(args.search, args.search_budget, args.seed)


def _numbers(text: str, option: str, kind) -> tuple:
    try:
        return tuple(kind(part) for part in text.split(",") if part.strip())
    except ValueError:
        example = "0.1,1,10 or none" if kind is float else "200,2000"
        raise ConfigError(f"{option} {text!r}: expected comma-separated "
                          f"{'numbers' if kind is float else 'integers'}, e.g. {example}") from None


def run(args) -> int:
    search = _search(args)  # refused before torch is imported
    from workbench.training.run import TrainConfig, train

    rec = sink = None
    if args.viewer != "off":
        from workbench.viz import blueprints, stream
        from workbench.viz.model import TrainingSink

        spec = stream.ViewerSpec.parse(args.viewer)
        if spec.mode == "save":
            spec = stream.ViewerSpec("save", str(workspace(args).output(spec.target)),
                                     force=args.force)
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
                                   args.force), workspace(args), progress=report, search=search)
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
        _print_search(rep.get("search"))
        if result.get("latency"):
            lat = result["latency"]
            print(f"  reading latency {lat['s'] * 1e3:.4g} ms, {lat['source']}: {lat['detail']}")
        print(f"  evaluate: workbench evaluate {args.out} --log FILE.mcap")
    if rep.get("diverged"):
        print(f"error: {rep['diverged']}", file=sys.stderr)
        return 1
    return 0
