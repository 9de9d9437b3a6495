"""``workbench logs``: inspect session logs."""

from __future__ import annotations

from pathlib import Path

from workbench.cli.common import print_json, workspace


def add(sub, parents) -> None:
    p = sub.add_parser("logs", help="inspect session logs", description=__doc__)
    verbs = p.add_subparsers(dest="logs_verb", metavar="ACTION", required=True)
    info = verbs.add_parser("info", parents=parents, help="channels, sample counts, duration, rates, metadata",
                            description="Print what a session log holds. A log cut short by a "
                                        "crash is read up to its last complete chunk, with a "
                                        "warning saying how much was recovered. For NAME.mcap "
                                        "of a session that did not finish, its "
                                        "NAME.partial.mcap is read, with a warning.")
    info.add_argument("file", type=Path, metavar="FILE.mcap", help="a session log")
    info.add_argument("--json", action="store_true", help="machine-readable output")
    info.set_defaults(run=run_info)


def describe(path: Path) -> dict:
    import warnings

    from workbench.logs import PartialLogWarning, read_log
    from workbench.logs.output import existing_log

    path, note = existing_log(path)  # runs/x.mcap of a session that failed: its .partial.mcap
    if note:
        warnings.warn(PartialLogWarning(note), stacklevel=2)
    log = read_log(path)
    topics = {}
    for name, topic in log.topics.items():
        frame = log.frame(name)
        t = frame["t_ns"].to_numpy()
        span = (t[-1] - t[0]) * 1e-9 if t.size > 1 else 0.0
        rate = (t.size - 1) / span if span > 0 else None
        topics[name] = {"samples": int(t.size), "messages": topic.messages,
                        "start_s": float(t[0]) * 1e-9 if t.size else None,
                        "end_s": float(t[-1]) * 1e-9 if t.size else None,
                        "duration_s": span + (1 / rate if rate else 0.0), "rate_hz": rate,
                        "columns": [{"name": c.name, "unit": c.unit, "role": c.role}
                                    for c in topic.columns]}
    return {"path": str(path), "complete": log.complete, "recovery": log.note,
            "loss": log.loss, "bytes": path.stat().st_size, "status": log.status,
            "topics": topics, "other_topics": log.other_topics,
            "attachments": sorted(log.attachments), "session": log.session, "end": log.end}


def run_info(args) -> int:
    d = describe(workspace(args).input(args.file))
    if args.json:
        print_json(d)
        return 0
    s = d["session"]
    state = "finished" if d["complete"] else "NOT finished (cut short; complete chunks read)"
    print(f"{d['path']} — {state}, status {d['status']}, {d['bytes'] / 1e6:.2f} MB")
    if s:
        plant = s.get("plant", {})
        print(f"  kind        {s.get('kind')}, created {s.get('created_utc')}")
        print(f"  plant       {plant.get('spec')} ({plant.get('kind')})"
              + (f" args {plant.get('args')}" if plant.get("args") else ""))
        exc = s.get("excitation")
        if exc:
            params = ", ".join(f"{k}={v}" for k, v in exc.items() if k != "kind" and v is not None)
            print(f"  excitation  {exc.get('kind')}: {params}")
        print(f"  seed        {s.get('seed')}")
        print(f"  rate        {s.get('rate_hz')} Hz"
              + (f", settled {s['settle_s']} s before logging" if s.get("settle_s") else ""))
        git = s.get("software", {}).get("git", {})
        print(f"  software    workbench {s.get('software', {}).get('workbench')} "
              f"@ {str(git.get('revision'))[:12]}{' (dirty)' if git.get('dirty') else ''}")
    for name, t in d["topics"].items():
        cols = ", ".join(f"{c['name']} [{c['unit']}]" for c in t["columns"])
        rate = f"{t['rate_hz']:.6g} Hz" if t["rate_hz"] else "—"
        start = f" from t = {t['start_s']:.3f} s" if t["start_s"] else ""
        print(f"  {name:<11} {t['samples']} samples, {t['duration_s']:.3f} s at {rate}{start}, "
              f"{t['messages']} messages")
        print(f"  {'':<11} {cols}")
    for name, n in d["other_topics"].items():
        print(f"  {name:<11} {n} messages")
    if d["attachments"]:
        print(f"  attachments {', '.join(d['attachments'])}")
    return 0
