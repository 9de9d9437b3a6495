"""Where a recording goes: ``--viewer off|save=FILE.rrd|serve[=PORT]|web[=PORT]|connect[=URL]|
spawn``.

Always an explicit `rerun.RecordingStream` (never the global one). ``serve`` hosts a gRPC
server; ``web`` hosts the same stream beside the web viewer bundled in the rerun-sdk wheel
(`workbench.viz.web`), so one printed URL opens the session, with its blueprint, in a browser.
Both bind 127.0.0.1 unless ``--bind`` names another address, and both check the address and
their ports before listening. ``spawn`` is the only mode that needs a display.
"""

from __future__ import annotations

import socket
import sys
import time
import uuid
from dataclasses import dataclass
from pathlib import Path

import rerun as rr

from workbench.errors import ConfigError, OutputExistsError, OutputPathError, WorkbenchError
from workbench.logs.output import partial_path, publish
from workbench.viz import network
from workbench.viz.web import DEFAULT_PAGE_PORT, PageServer, viewer_assets

APP_ID = "workbench"
DEFAULT_PORT = 9876
MODES = ("off", "save", "serve", "web", "connect", "spawn")
_PAGES: dict[int, PageServer] = {}  # id(recording) -> its page server, stopped by `close`
_SAVES: dict[int, tuple[Path, Path, bool]] = {}  # open save streams: (written, target, force)


@dataclass(frozen=True)
class ViewerSpec:
    """A parsed ``--viewer``: ``mode``, a file or URL ``target``, a ``port`` (serve, web)."""

    mode: str  # one of MODES
    target: str | None = None
    port: int | None = None
    force: bool = False  # save: replace an existing file

    @classmethod
    def parse(cls, text: str | None) -> ViewerSpec:
        text = (text or "off").strip()
        mode, _, target = text.partition("=")
        if mode not in MODES:
            raise ConfigError(f"--viewer {text!r}: choose off, save=FILE.rrd, serve[=PORT], "
                              "web[=PORT], connect[=URL] or spawn")
        if mode in ("serve", "web"):
            return cls(mode, port=parse_port(target, f"--viewer {mode}=PORT", mode) if target
                       else None)
        if mode == "save" and not target:
            raise ConfigError("--viewer save needs a file: --viewer save=runs/session.rrd")
        if mode == "save" and not target.endswith(".rrd"):
            raise ConfigError(f"--viewer save={target}: the file must end in .rrd")
        return cls(mode, target or None)


def parse_port(text: str, option: str, mode: str) -> int:
    """A TCP port; ``web`` needs the next one free too (its stream)."""
    top = 65534 if mode == "web" else 65535
    try:
        port = int(text)
    except ValueError:
        port = 0
    if not 1 <= port <= top:
        raise ConfigError(f"{option}: {text!r} is not a port from 1 to {top} (e.g. "
                          f"{option.replace('PORT', str(DEFAULT_PAGE_PORT + 100))})")
    return port


@dataclass(frozen=True)
class Serving:
    """The address and ports a ``serve``/``web`` spec listens on (``page`` None for serve)."""

    bind: str
    stream: int
    page: int | None


def prepare(spec: ViewerSpec, bind: str = network.LOOPBACK) -> None:
    """Before any work: `check`, and read the web viewer's files (about a second), so that
    opening the stream at a live session's first block does not stall its loop."""
    check(spec, bind)
    if spec.mode == "web":
        viewer_assets()


def check(spec: ViewerSpec, bind: str = network.LOOPBACK) -> Serving | None:
    """Validate ``--bind`` and refuse taken ports before any work (None unless serving)."""
    if spec.mode not in ("serve", "web"):
        return None
    bind = network.bind_address(bind)
    if spec.mode == "serve":
        plan = Serving(bind, spec.port or DEFAULT_PORT, None)
        network.claim(bind, plan.stream, "the stream", "--viewer serve=PORT (view: --port)")
        return plan
    page = spec.port or DEFAULT_PAGE_PORT
    plan = Serving(bind, page + 1, page)
    for port, what in ((page, "the viewer page"), (page + 1, "the stream, one above the page")):
        network.claim(bind, port, what, "--viewer web=PORT (view: --port); the stream takes "
                                        "the next port")
    return plan


def open_stream(spec: ViewerSpec, *, name: str, blueprint=None, bind: str = network.LOOPBACK,
                out=sys.stderr) -> rr.RecordingStream | None:
    """A recording stream for ``spec`` (None for ``off``). Call `close` when done."""
    if spec.mode == "off":
        return None
    plan = check(spec, bind)
    page = None
    if spec.mode == "web":
        page = PageServer(plan.bind, plan.page, viewer_assets(), plan.stream)
    rec = rr.RecordingStream(APP_ID, recording_id=str(uuid.uuid4()))
    try:
        _attach(rec, spec, plan, blueprint)
    except BaseException:
        if page is not None:
            page.close()
        raise
    if page is not None:
        _PAGES[id(rec)] = page
        _print_web(name, plan, out)
    elif plan is not None:
        url = network.stream_url(plan.bind, plan.stream)
        _warn_exposed(plan.bind, out)
        print(f"serving {name} to Rerun at {url}\n  open it: rerun --connect {url}   (in a "
              f"browser instead: --viewer web, or workbench view … --web)", file=out)
    rec.send_recording_name(name)
    return rec


def _attach(rec: rr.RecordingStream, spec: ViewerSpec, plan: Serving | None, blueprint) -> None:
    if plan is not None:
        origins = network.page_origins(plan.bind, plan.page) if plan.page else None
        ip = f"[{plan.bind}]" if ":" in plan.bind else plan.bind  # rerun parses "IP:PORT"
        sink = rr.GrpcServerSink(bind_ip=ip, port=plan.stream, cors_allow_origin=origins)
        rec.set_sinks(sink, default_blueprint=blueprint)
        _wait_listening(plan)
    elif spec.mode == "save":
        path = check_save(spec)
        written = partial_path(path)  # moved onto path by close(), only if the work succeeded
        rec.save(str(written), default_blueprint=blueprint)
        _SAVES[id(rec)] = (written, path, spec.force)
    elif spec.mode == "connect":
        rec.connect_grpc(spec.target or f"rerun+http://127.0.0.1:{DEFAULT_PORT}/proxy",
                         default_blueprint=blueprint)
    else:  # spawn: a native viewer, needs a display
        rec.spawn(default_blueprint=blueprint)


def _wait_listening(plan: Serving, timeout_s: float = 10.0) -> None:
    """rerun binds its gRPC server on a thread and only logs a failure: say "serving" only
    once the port answers (it was free a moment ago, so the listener is ours)."""
    host = network.url_host(plan.bind)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            socket.create_connection((host, plan.stream), timeout=0.5).close()
            return
        except OSError:
            time.sleep(0.02)
    raise WorkbenchError(f"rerun's stream server did not start listening on "
                         f"{network.host_port(plan.bind, plan.stream)} within {timeout_s:.0f} s")


def _warn_exposed(bind: str, out) -> None:
    if not network.is_local_only(bind):
        where = "every network this machine is on" if network.is_every_interface(bind) else bind
        print(f"warning: --bind {bind}: the session's data (and the viewer) are open to every "
              f"machine that reaches {where}, with no password and no encryption; leave --bind "
              f"out to serve this machine only", file=out)


def _print_web(name: str, plan: Serving, out) -> None:
    url = network.page_url(plan.bind, plan.page, plan.stream)
    _warn_exposed(plan.bind, out)
    print(f"open the viewer in a browser: {url}", file=out)
    scope = f"{plan.bind} (this machine only)" if network.is_local_only(plan.bind) else plan.bind
    print(f"  {name}: the page on port {plan.page} and the live stream on {plan.stream} listen "
          f"on {scope}, until the command ends; nothing is fetched from outside", file=out)
    if network.is_every_interface(plan.bind):
        print("  from another machine: the same URL with 127.0.0.1 replaced (twice) by this "
              "machine's address", file=out)
    elif network.is_local_only(plan.bind):
        page, stream = (network.host_port(plan.bind, p) for p in (plan.page, plan.stream))
        print(f"  from another machine: ssh -N -L {plan.page}:{page} -L {plan.stream}:{stream} "
              "USER@THIS-MACHINE, then open the same URL there (docs/viz.md)", file=out)


def check_save(spec: ViewerSpec) -> Path:
    """Refuse a save target before any work: not ``.rrd``, a directory, or an existing file
    without ``--force``; create its folder."""
    path = Path(spec.target)
    if path.suffix != ".rrd":
        raise ConfigError(f"{path}: a Rerun recording must end in .rrd")
    if path.is_dir():
        raise OutputPathError(f"{path} is a directory; give a file name such as "
                              f"{path / 'view.rrd'}")
    if path.exists() and not spec.force:
        raise OutputExistsError(f"{path} exists; choose another file or pass --force to "
                                "replace it")
    path.parent.mkdir(parents=True, exist_ok=True)
    return path


def close(rec: rr.RecordingStream | None, *, ok: bool = True) -> None:
    """Flush and finish: a saved file gets its footer only here, and is moved onto its target
    if ``ok`` (else its partial file is removed); servers stop listening."""
    if rec is not None:
        rec.flush()
        rec.disconnect()
        page = _PAGES.pop(id(rec), None)
        if page is not None:
            page.close()
        saved = _SAVES.pop(id(rec), None)
        if saved is not None:
            written, path, force = saved
            if ok:
                publish(written, path, force=force)
            else:
                written.unlink(missing_ok=True)
