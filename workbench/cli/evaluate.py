"""``workbench evaluate``: one-step and free-run accuracy of a model on logs or a dataset split."""

from __future__ import annotations

import json
from pathlib import Path

from workbench.cli.common import print_json, workspace
from workbench.pipeline.recipe_model import ARGS


def add(sub, parents) -> None:
    p = sub.add_parser("evaluate", help="one-step and free-run errors of a model",
                       description=__doc__, parents=parents)
    p.add_argument("model", type=Path, metavar="models/NAME", help="the model folder")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--log", type=Path, action="append", metavar="FILE.mcap",
                     help="a session log (repeatable: one table row each, e.g. sines of "
                          "several frequencies)")
    src.add_argument("--dataset", metavar="NAME[@vN]",
                     help="a dataset version: evaluate on its --split")
    p.add_argument("--split", default="test", choices=["train", "val", "test"],
                   help="the dataset split (default: %(default)s)")
    p.add_argument("--json", action="store_true", help="print the errors as JSON")
    p.add_argument("--analysis", action="store_true",
                   help="add the system-identification analysis (NRMS, residual ACF/CCF, the "
                        "BLA of a periodic multisine log against the linearised model, ARX "
                        "order by AIC/FPE, LM parameter covariance; docs/analysis.md)")
    p.add_argument("--figures", type=Path, metavar="DIR",
                   help="with --analysis: write report.md, evaluation.json and PNG/SVG figures "
                        "(free run, error, hysteresis loop, Bode) into DIR")
    p.add_argument("--force", action="store_true", help="replace the report in --figures DIR")
    p.declare(reads=(ARGS, "log"), datasets=("dataset",))
    p.set_defaults(run=run)


def run(args) -> int:
    from workbench.datasets import DatasetVersion
    from workbench.errors import ConfigError
    from workbench.evaluation import evaluate_folder

    ws = workspace(args)
    if args.figures is not None and not args.analysis:
        raise ConfigError("--figures DIR needs --analysis (the figures draw it)")
    figures = ws.output(args.figures) if args.figures is not None else None
    if figures is not None:
        from workbench.analysis.folder import refuse_existing

        refuse_existing(figures, force=args.force)
    result = evaluate_folder(
        ws.input(args.model), logs=[ws.input(p) for p in args.log] if args.log else None,
        dataset=None if args.log else DatasetVersion.open(args.dataset, ws), split=args.split,
        analysis=args.analysis, figures=figures)
    result["model"], unit = str(args.model), result["unit"]
    if figures is not None:
        _write_report(figures, result)
    if args.json:
        print_json(result)
        return 0
    print(f"{args.model} ({result['family']}, trained on {result['trained_on']}); errors in "
          f"{unit}")
    print(f"  {'record':<24} {'signal':<20} {'':<9} {'RMS':>10} {'MAX':>10} {'NRMSE %':>8} "
          f"{'fit %':>7}")
    for row in result["records"] + [{"record": "all", "label": "", **{
            k: result[k] for k in ("one_step", "free_run")}}]:
        for kind in ("free_run", "one_step"):
            e = row[kind]
            print(f"  {row['record'][:24]:<24} {row['label'][:20]:<20} "
                  f"{kind.replace('_', '-'):<9} {e['rmse']:>10.4g} {e['max']:>10.4g} "
                  f"{100 * e['nrmse']:>8.3f} {e['fit_percent']:>7.2f}")
    if args.analysis:
        from workbench.analysis.markdown import markdown

        print()
        print("## Fit" + markdown(result).split("\n## Fit", 1)[1])
    if figures is not None:
        print(f"report: {figures / 'report.md'} ({len(result['figures'])} figure files)")
    return 0


def _write_report(folder: Path, result: dict) -> None:
    from workbench.analysis.folder import write_text
    from workbench.analysis.markdown import markdown

    write_text(folder / "evaluation.json", json.dumps(result, indent=1, default=str))
    write_text(folder / "report.md", markdown(result, result["figures"]))
