"""``workbench datasets``: build immutable dataset versions from session logs and check them."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from workbench.cli.common import positive_float, print_json, workspace

CREATE_EPILOG = """examples:
  workbench datasets create p753id --from runs/train.mcap
  workbench datasets create mix --from runs/a.mcap --from runs/b.mcap --split-by log \\
      --split 0.5,0.25,0.25 --resample 5000
  workbench datasets create cut --from runs/a.mcap --segment 2:12

Splits are contiguous: within each segment (or, with --split-by log, whole logs in the order
given) the first fraction trains, the next validates, the last tests; nothing is shuffled.
Creating again from identical inputs prints the existing version."""


def add(sub, parents) -> None:
    p = sub.add_parser("datasets", help="versioned datasets: create, build, list, show, verify",
                       description=__doc__)
    verbs = p.add_subparsers(dest="datasets_verb", metavar="ACTION", required=True)
    create = verbs.add_parser("create", parents=parents, help="build a version from session logs",
                              epilog=CREATE_EPILOG,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    create.add_argument("name", help="the dataset's name; the version is NAME@vN")
    create.add_argument("--from", dest="sources", action="append", required=True,
                        metavar="LOG", help="a session log (repeatable)")
    create.add_argument("--split", default="0.7,0.15,0.15", metavar="TRAIN,VAL,TEST",
                        help="contiguous fractions per segment (default: %(default)s)")
    create.add_argument("--split-by", choices=["segment", "log"], default="segment",
                        help="split each segment in time, or whole logs in the order given "
                             "(default: %(default)s)")
    create.add_argument("--resample", type=positive_float, metavar="HZ",
                        help="resample every source to this rate (default: keep the logs' rate)")
    create.add_argument("--segment", action="append", default=[], metavar="START:END",
                        help="keep only these seconds of each log (repeatable)")
    create.add_argument("--columns", metavar="A,B,…", help="default: all that every log shares")
    create.add_argument("--allow-truncated", action="store_true",
                        help="use what a log cut short by a crash recovered")
    create.add_argument("--json", action="store_true", help="print the version as JSON")
    create.declare(reads=("from",), dataset_out=True)
    create.set_defaults(run=run_create)
    build = verbs.add_parser("build", parents=parents, help="build from datasets/NAME.toml")
    build.add_argument("spec", type=Path, metavar="NAME.toml", help="a committed dataset recipe")
    build.add_argument("--json", action="store_true", help="print the version as JSON")
    build.set_defaults(run=run_build)
    ls = verbs.add_parser("list", parents=parents, help="datasets and their versions")
    ls.add_argument("--json", action="store_true",
                    help="print the versions as JSON: id, rows, rate, sources, created, ok")
    ls.set_defaults(run=run_list)
    for name, helptext in (("show", "a version's manifest"),
                           ("verify", "re-hash manifest, data and sources (NAME: every version)")):
        v = verbs.add_parser(name, parents=parents, help=helptext)
        v.add_argument("ref", metavar="NAME[@vN]",
                       help="a dataset (its latest version) or one version")
        v.add_argument("--json", action="store_true", help="print the result as JSON")
        v.set_defaults(run=run_show if name == "show" else run_verify)


def run_create(args) -> int:
    from workbench.datasets import BuildConfig, parse_segment, parse_split

    config = BuildConfig(
        name=args.name, sources=tuple(args.sources), split=parse_split(args.split),
        split_by=args.split_by, resample_hz=args.resample,
        segments=tuple(parse_segment(s) for s in args.segment),
        columns=tuple(c.strip() for c in args.columns.split(",")) if args.columns else None,
        allow_truncated=args.allow_truncated)
    return _build(config, args)


def run_build(args) -> int:
    from workbench.datasets import load_toml

    return _build(load_toml(workspace(args).input(args.spec)), args)


def _build(config, args) -> int:
    from workbench.datasets import create

    def on_source(i, n, path):
        print(f"  reading {path.name} ({i + 1}/{n})", file=sys.stderr)

    result = create(config, workspace(args), on_source=on_source)
    m = result.manifest
    if args.json:
        print_json({"id": result.ref.id, "created": result.created, "path": str(result.ref.path),
                    "rows": {s: v["rows"] for s, v in m["splits"].items()}})
        return 0
    state = "created" if result.created else "unchanged (identical inputs): existing version"
    print(f"{result.ref.id}  {state}")
    rows = ", ".join(f"{s} {v['rows']}" for s, v in m["splits"].items())
    print(f"  {len(m['sources'])} source(s), {m['rate_hz']:g} Hz, rows: {rows}")
    print(f"  {result.ref.path}")
    return 0


def run_list(args) -> int:
    from workbench.datasets import Store

    store = Store(workspace(args))
    rows = [_listed(store, name, v) for name in store.names() for v in store.versions(name)]
    if args.json:
        print_json(rows)
        return 0
    if not rows:
        print(f"no datasets in {store.root}")
    for r in rows:
        if not r["ok"]:
            print(f"{r['id']:<24} DAMAGED: its manifest is unreadable or changed; run "
                  f"`workbench datasets verify {r['id']}`")
            continue
        print(f"{r['id']:<24} {r['rows']:>10} rows  {r['rate_hz']:>8g} Hz  "
              f"{r['sources']} source(s)  {r['created_utc'] or '?'}")
    return 0


def _listed(store, name: str, version: int) -> dict:
    """One version as `datasets list` shows it; ``ok`` False for an unreadable manifest."""
    from workbench.errors import LogFormatError

    ref = store.resolve(f"{name}@v{version}")
    try:
        m = store.manifest(ref)
    except LogFormatError:
        return {"id": ref.id, "ok": False, "path": str(ref.path)}
    return {"id": ref.id, "ok": True, "rows": sum(s["rows"] for s in m["splits"].values()),
            "rate_hz": m["rate_hz"], "sources": len(m["sources"]),
            "created_utc": m.get("created_utc"), "path": str(ref.path)}


def run_show(args) -> int:
    from workbench.datasets import Store

    store = Store(workspace(args))
    ref = store.resolve(args.ref)
    m = store.manifest(ref)
    if args.json:
        print_json(m)
        return 0
    print(f"{ref.id}  ({ref.path})")
    print(f"  created {m.get('created_utc', '?')}, rate {m['rate_hz']:g} Hz, fingerprint "
          f"{m['fingerprint'][:16]}…")
    for s in m["sources"]:
        print(f"  source {s['path']}  sha256 {s['sha256'][:16]}…  {s['rows']} rows")
    for name, split in m["splits"].items():
        print(f"  {name:<5} {split['rows']:>9} rows in {len(split['segments'])} segment(s)")
    print("  columns (train statistics):")
    for c in m["columns"][1:]:
        st = m["statistics"]["columns"].get(c["name"], {})
        print(f"    {c['name']:<18} [{c['unit'] or '?'}]  mean {st.get('mean', 0):.6g}  "
              f"std {st.get('std', 0):.6g}  range {st.get('min', 0):.6g}…{st.get('max', 0):.6g}")
    return 0


def run_verify(args) -> int:
    """``NAME@vN`` checks that version; a bare ``NAME`` checks every version of it."""
    from workbench.datasets import Store

    store = Store(workspace(args))
    if "@" in args.ref:
        refs = [store.resolve(args.ref)]
    else:
        latest = store.resolve(args.ref)  # refuses an unknown name with the known ones
        refs = [store.resolve(f"{latest.name}@v{v}") for v in store.versions(latest.name)]
    results = [(ref, *store.verify(ref)) for ref in refs]
    if args.json:
        rows = [{"id": ref.id, "ok": not problems, "problems": problems, "notes": notes}
                for ref, problems, notes in results]
        print_json(rows[0] if "@" in args.ref else {"name": refs[0].name, "ok": all(
            r["ok"] for r in rows), "versions": rows})
    else:
        for ref, problems, notes in results:
            for note in notes:
                print(f"note: {note}", file=sys.stderr)
            for problem in problems:
                print(f"MISMATCH: {problem}")
            if not problems:
                print(f"{ref.id}: OK (manifest, data and sources match the build)")
    return 1 if any(problems for _, problems, _ in results) else 0
