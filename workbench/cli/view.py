"""``workbench view``: session logs and model artifacts in Rerun, without writing code.

A session log opens with its default layout (reference, measurement, command, error, the
hysteresis loop over a trailing window, controller internals, the session record); several
logs open side by side (PID vs NMPC on one reference); a model folder shows its free run and
one-step prediction against the measured data it was validated on, with the errors and its
training stages. ``--save FILE.rrd`` writes a file (open it with ``rerun FILE.rrd``; an
existing file is replaced only with ``--force``, and only once the recording is complete);
``--web`` serves it to a browser with the web viewer bundled in rerun (offline, one URL);
otherwise the recording is served to a native viewer. Both serve on 127.0.0.1 until Ctrl-C.
"""

from __future__ import annotations

import contextlib
import sys
import time
from pathlib import Path

from workbench.cli.common import print_json, workspace
from workbench.errors import ConfigError
from workbench.pipeline.recipe_model import ARGS


def add(sub, parents) -> None:
    p = sub.add_parser("view", help="look at logs and models in Rerun", description=__doc__,
                       parents=parents)
    p.add_argument("paths", nargs="+", type=Path, metavar="PATH",
                   help="session logs (.mcap), a model folder (models/NAME) or a dataset "
                        "(NAME@vN, or NAME for its latest version)")
    out = p.add_mutually_exclusive_group()
    out.add_argument("--save", type=Path, metavar="FILE.rrd", help="write a Rerun file")
    p.add_argument("--force", action="store_true", help="replace an existing --save file")
    out.add_argument("--web", action="store_true",
                     help="serve to a browser: rerun's bundled web viewer (port 9090, see "
                          "--port) and the stream (the next port), offline; prints the URL")
    out.add_argument("--serve", action="store_true",
                     help="serve to a native viewer: rerun --connect (the default)")
    out.add_argument("--connect", nargs="?", const="", metavar="URL",
                     help="send to a running viewer (default rerun+http://127.0.0.1:9876/proxy)")
    p.add_argument("--port", metavar="PORT",
                   help="--web: the page's port (default 9090; the stream takes the next one); "
                        "--serve: the stream's port (default 9876)")
    p.add_argument("--bind", default="127.0.0.1", metavar="ADDRESS",
                   help="address --web/--serve listen on (default: %(default)s, this machine "
                        "only; another address opens your data to that network)")
    p.add_argument("--log", type=Path, metavar="FILE.mcap",
                   help="for a model: the record to run it on (default: its dataset's "
                        "validation split)")
    p.add_argument("--json", action="store_true",
                   help="print what was viewed as JSON (mode, target, sources) instead of "
                        "the text line: once a --save file is written, or as serving starts")
    p.declare(reads=(ARGS, "log"), writes=("save",))
    p.set_defaults(run=run)


def run(args) -> int:
    ws = workspace(args)
    if len(args.paths) == 1 and _is_dataset(ws, str(args.paths[0])):
        return _dataset(args, ws, str(args.paths[0]))
    paths = [ws.input(p) for p in args.paths]
    models = [p for p in paths if p.is_dir()]
    logs = [p for p in paths if not p.is_dir()]
    if models and logs or len(models) > 1:
        raise ConfigError("view takes session logs, or one model folder — not both")
    from workbench.viz import blueprints, stream

    spec = _spec(args, ws)
    if models:
        from workbench.viz.model import view_model

        rec = stream.open_stream(spec, name=models[0].name, blueprint=blueprints.model(),
                                 bind=args.bind)
        with _finishing(rec, spec, _summary(args, spec, models)):
            view_model(rec, models[0], ws, log=ws.input(args.log) if args.log else None)
        return 0
    from workbench.logs import read_log
    from workbench.viz.session import log_sessions

    read = [read_log(p) for p in logs]
    names = list(read[0].frame().columns)
    labels = _labels(logs) if len(logs) > 1 else None
    tracks = read[0].session.get("tracks", "displacement")
    bp = blueprints.side_by_side(labels, names) if labels else blueprints.session(names,
                                                                                   tracks=tracks)
    rec = stream.open_stream(spec, name=", ".join(p.name for p in logs), blueprint=bp,
                             bind=args.bind)
    with _finishing(rec, spec, _summary(args, spec, logs)):
        log_sessions(rec, read, labels)
    return 0


def _is_dataset(ws, ref: str) -> bool:
    from workbench.datasets.store import Store

    return "@" in ref or (not ws.input(ref).exists() and bool(Store(ws).versions(ref)))


def _dataset(args, ws, ref: str) -> int:
    from workbench.datasets import DatasetVersion
    from workbench.datasets.spec import SPLITS
    from workbench.viz import blueprints, stream
    from workbench.viz.dataset import view_dataset

    ds = DatasetVersion.open(ref, ws)
    spec = _spec(args, ws)
    rec = stream.open_stream(spec, name=ds.id, blueprint=blueprints.dataset(SPLITS),
                             bind=args.bind)
    with _finishing(rec, spec, _summary(args, spec, [ds.id])):
        view_dataset(rec, ds)
    return 0


def _spec(args, ws):
    from workbench.viz import stream

    if args.port is not None and (args.save or args.connect is not None):
        raise ConfigError("--port is for --web and --serve; --save writes a file and "
                          "--connect takes the viewer's URL")
    if args.save:
        spec = stream.ViewerSpec("save", str(ws.output(args.save)), force=args.force)
        stream.check_save(spec)  # before any work
        return spec
    if args.connect is not None:
        return stream.ViewerSpec("connect", args.connect or None)
    mode = "web" if args.web else "serve"
    port = None if args.port is None else stream.parse_port(args.port, "--port PORT", mode)
    spec = stream.ViewerSpec(mode, port=port)
    stream.check(spec, args.bind)  # a bad --bind or a taken port, before reading anything
    return spec


def _labels(paths: list[Path]) -> list[str]:
    stems = [p.stem for p in paths]
    return stems if len(set(stems)) == len(stems) else [f"{i}_{s}" for i, s in enumerate(stems)]


def _summary(args, spec, sources) -> dict | None:
    """What ``--json`` prints (None without it)."""
    if not args.json:
        return None
    return {"mode": spec.mode, "target": spec.target, "port": spec.port,
            "sources": [str(s) for s in sources]}


@contextlib.contextmanager
def _finishing(rec, spec, summary: dict | None = None):
    """Finish the recording after the work; a saved file takes its name only if it succeeded."""
    from workbench.viz import stream

    try:
        yield
    except BaseException:
        stream.close(rec, ok=False)
        raise
    _finish(rec, spec, summary)


def _finish(rec, spec, summary: dict | None = None) -> None:
    from workbench.viz import stream

    if spec.mode == "save":
        stream.close(rec)
        if summary is not None:
            print_json(summary)
        else:
            print(f"wrote {spec.target} — open it: rerun {spec.target}")
        return
    if summary is not None:
        print_json(summary)
        sys.stdout.flush()
    if spec.mode in ("serve", "web"):
        print("serving until Ctrl-C", flush=True, file=sys.stderr if summary else sys.stdout)
        try:
            while True:
                time.sleep(1)
        except KeyboardInterrupt:
            pass
    stream.close(rec)
