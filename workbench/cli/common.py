"""Argument helpers shared by verbs."""

from __future__ import annotations

import argparse
import json
import math
import shlex
import sys
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from tqdm import tqdm


def workspace_parent() -> argparse.ArgumentParser:
    """``--workspace DIR`` for every verb: where runs/, datasets/ and models/ live."""
    from workbench.cli.verbs import VerbParser

    parent = VerbParser(add_help=False)
    parent.add_argument("--workspace", metavar="DIR",
                        help="workspace holding runs/, datasets/, models/ (default: "
                             "$WORKBENCH_HOME, else the current directory); relative paths "
                             "are taken from it")
    return parent


def workspace(args):
    from workbench.workspace import Workspace

    return Workspace.resolve(args.workspace)


def finite_float(text: str) -> float:
    """An argparse type: a number that is not NaN or ±inf (no bound check catches those)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text}")
    return value


def positive_float(text: str) -> float:
    value = finite_float(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text}")
    return value


def nonnegative_float(text: str) -> float:
    value = finite_float(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be ≥ 0, got {text}")
    return value


MAX_SETTLE_S = 600.0  # a settling phase is rendered whole: bound it (10 min settles any creep)


def settle_seconds(text: str) -> float:
    value = nonnegative_float(text)
    if value > MAX_SETTLE_S:
        raise argparse.ArgumentTypeError(f"must be at most {MAX_SETTLE_S:g} s, got {text}")
    return value


def count(minimum: int, maximum: int | None = None):
    """An argparse type: an integer in [minimum, maximum]."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if value < minimum or (maximum is not None and value > maximum):
            span = f"≥ {minimum}" if maximum is None else f"in {minimum}…{maximum}"
            raise argparse.ArgumentTypeError(f"must be an integer {span}, got {value}")
        return value
    parse.__name__ = "integer"
    return parse


def band(text: str) -> tuple[float, float]:
    lo, sep, hi = text.partition(":")
    try:
        if not sep:
            raise ValueError
        lo_hz, hi_hz = float(lo), float(hi)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected LO:HI in Hz, e.g. 1:200, got {text!r}") from None
    if not (math.isfinite(lo_hz) and math.isfinite(hi_hz) and 0 < lo_hz < hi_hz):
        raise argparse.ArgumentTypeError(f"need finite 0 < LO < HI in Hz, e.g. 1:200, got {text!r}")
    return lo_hz, hi_hz


def seed(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"seed must be an integer, got {text!r}") from None
    if not 0 <= value < 2**63:
        raise argparse.ArgumentTypeError(f"seed must be in 0…2^63−1, got {value}")
    return value


def add_plant_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--plant", default="p753", metavar="SPEC",
                        help="a simulator preset (p753, pk4fyc2, selfsensing250, passd; "
                             "see: workbench plants list) or a plugin py:MODULE:CLASS "
                             "(default: %(default)s)")
    parser.add_argument("--plant-arg", action="append", default=[], metavar="KEY=VALUE",
                        help="override a preset parameter (e.g. payload_g=260, "
                             "sensor.noise_nm_rms=2) or pass a plugin constructor argument; "
                             "repeatable")
    parser.add_argument("--rate", type=positive_float, metavar="HZ",
                        help="control rate; the plant's default when omitted")


def plant_spec(args):
    """The `PlantSpec` of ``--plant``, ``--plant-arg`` and ``--rate``."""
    from workbench.composition.plants import PlantSpec
    from workbench.config import parse_assignments

    return PlantSpec(args.plant, parse_assignments(args.plant_arg, option="--plant-arg"),
                     args.rate)


def progress(total: int, desc: str, unit: str = "sample") -> tqdm:
    """A progress bar on stderr; silent when stderr is not a terminal (logs, CI)."""
    from tqdm import tqdm  # imported with the first bar: 75 ms that a short verb need not wait

    return tqdm(total=total, desc=desc, unit=unit, unit_scale=True, file=sys.stderr,
                disable=None, dynamic_ncols=True, leave=False)


class Progress:
    """``progress(done, total)`` for a stage whose total is known only once it starts; the
    bar appears on the first call. Close it in a ``finally``."""

    def __init__(self, desc: str, unit: str = "sample"):
        self.desc, self.unit, self.bar = desc, unit, None
        self.silent: bool | None = None

    def __call__(self, done: int, total: int) -> None:
        if self.bar is None:
            if self.silent is None:  # as tqdm's disable=None decides, without importing it
                self.silent = not (hasattr(sys.stderr, "isatty") and sys.stderr.isatty())
            if self.silent:
                return
            self.bar = progress(total, self.desc, self.unit)
        self.bar.update(done - self.bar.n)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def print_json(data: Any) -> None:
    print(json.dumps(data, indent=2, default=str))


def add_viewer_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--viewer", default="off", metavar="MODE",
                        help="watch it in Rerun: off (default), save=FILE.rrd, web[=PORT] (in a "
                             "browser, offline: the web viewer bundled with rerun on PORT, "
                             "default 9090, the stream on PORT+1; prints the URL), serve[=PORT] "
                             "(a native viewer connects to PORT, default 9876), connect[=URL] (a "
                             "running viewer) or spawn (a native viewer; needs a display)")
    parser.add_argument("--bind", default="127.0.0.1", metavar="ADDRESS",
                        help="address --viewer web/serve listen on (default: %(default)s, this "
                             "machine only; another address opens the session's data to that "
                             "network)")


class LiveView:
    """A session streamed to Rerun block by block while it runs (``--viewer``)."""

    def __init__(self, args, *, name: str, session: dict | None = None):
        self.args, self.name, self.session = args, name, session
        self.rec = self.sink = None
        self.mode = "off"
        if (args.viewer or "off").strip() == "off":
            return  # rerun is not even imported (seconds at start-up)
        from workbench.viz import stream

        spec = stream.ViewerSpec.parse(args.viewer)  # refuse a bad --viewer before any work
        if spec.mode == "save":  # refused now if it exists, not when the first block comes
            spec = stream.ViewerSpec("save", str(workspace(args).output(spec.target)),
                                     force=getattr(args, "force", False))
            stream.check_save(spec)
        stream.prepare(spec, args.bind)  # and a bad --bind or a taken port
        self.spec, self.mode = spec, spec.mode

    @property
    def on(self) -> bool:
        return self.mode != "off"

    def __call__(self, block) -> None:
        if self.sink is None:  # the channels are known with the first block
            from workbench.signals import BY_NAME
            from workbench.viz import blueprints, stream
            from workbench.viz.session import SessionSink

            names = list(block)
            tracks = (self.session or {}).get("tracks", "displacement")
            self.rec = stream.open_stream(self.spec, name=self.name,
                                          blueprint=blueprints.session(names, tracks=tracks),
                                          bind=self.args.bind)
            units = {n: BY_NAME[n].unit for n in names if n in BY_NAME}
            self.sink = SessionSink(self.rec, names, units=units, tracks=tracks)
            if self.session:
                self.sink.metadata(self.session)
        self.sink.block(block)

    def close(self) -> None:
        if self.rec is None:
            return
        from workbench.viz import stream

        stream.close(self.rec)
        if self.spec.mode == "save":
            print(f"  rerun         {self.spec.target} — open it: rerun {self.spec.target}",
                  file=sys.stderr)
        elif self.spec.mode in ("web", "serve") and getattr(self.args, "out", None):
            again = [str(self.args.out), f"--{self.spec.mode}"]
            again += ["--port", str(self.spec.port)] if self.spec.port else []
            again += ["--bind", self.args.bind] if self.args.bind != "127.0.0.1" else []
            again += ["--workspace", self.args.workspace] if self.args.workspace else []
            print(f"  rerun         the viewer's servers stopped with the run; look again: "
                  f"{shlex.join(['workbench', 'view', *again])}", file=sys.stderr)


def add_executor_options(parser: argparse.ArgumentParser, what: str) -> None:
    """``--jobs N`` and ``--executor local|ray|ray://HOST:PORT`` (`workbench.executor`)."""
    parser.add_argument("--jobs", type=count(1), metavar="N",
                        help=f"{what} (default: this machine's cores; 1 runs one at a time, "
                             "in order)")
    parser.add_argument("--executor", default="local", metavar="local|ray|ray://HOST:PORT",
                        help="where they run: local processes (default), a local Ray started "
                             "on demand with --jobs CPUs, or a running Ray cluster (whose "
                             "nodes must see the workspace at the same path); Ray is the "
                             "'ray' extra: pip install 'workbench[ray]'")


def executor_spec(args):
    """The `ExecutorSpec` of ``--jobs``/``--executor``; refuses Ray if it is not installed
    or (``ray://``) nothing answers at its address, before anything runs."""
    from workbench.executor import check_reachable, parse_executor, ray_module

    spec = parse_executor(args.executor, args.jobs)
    if spec.kind == "ray":
        ray_module()
        if spec.address:
            check_reachable(spec.address)
    return spec
