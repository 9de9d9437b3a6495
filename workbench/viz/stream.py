"""Where a recording goes: ``--viewer off|save=FILE.rrd|serve|connect[=URL]|spawn``.

Always an explicit `rerun.RecordingStream` (never the global one). ``serve`` hosts a gRPC
server bound to 127.0.0.1 (``--bind`` for another address) and prints the URLs to open it;
``spawn`` is the only mode that needs a display.
"""

from __future__ import annotations

import sys
import uuid
from dataclasses import dataclass
from pathlib import Path

import rerun as rr

from workbench.errors import ConfigError, OutputExistsError, OutputPathError
from workbench.logs.output import partial_path, publish

APP_ID = "workbench"
DEFAULT_PORT = 9876
_SAVES: dict[int, tuple[Path, Path, bool]] = {}  # open save streams: (written, target, force)


@dataclass(frozen=True)
class ViewerSpec:
    mode: str  # off | save | serve | connect | spawn
    target: str | None = None
    force: bool = False  # save: replace an existing file

    @classmethod
    def parse(cls, text: str | None) -> ViewerSpec:
        text = (text or "off").strip()
        mode, _, target = text.partition("=")
        if mode not in ("off", "save", "serve", "connect", "spawn"):
            raise ConfigError(f"--viewer {text!r}: choose off, save=FILE.rrd, serve, "
                              "connect[=URL] or spawn")
        if mode == "save" and not target:
            raise ConfigError("--viewer save needs a file: --viewer save=runs/session.rrd")
        if mode == "save" and not target.endswith(".rrd"):
            raise ConfigError(f"--viewer save={target}: the file must end in .rrd")
        return cls(mode, target or None)


def open_stream(spec: ViewerSpec, *, name: str, blueprint=None, bind: str = "127.0.0.1",
                port: int = DEFAULT_PORT, out=sys.stderr) -> rr.RecordingStream | None:
    """A recording stream for ``spec`` (None for ``off``). Call `close` when done."""
    if spec.mode == "off":
        return None
    rec = rr.RecordingStream(APP_ID, recording_id=str(uuid.uuid4()))
    if spec.mode == "save":
        path = check_save(spec)
        written = partial_path(path)  # moved onto path by close(), only if the work succeeded
        rec.save(str(written), default_blueprint=blueprint)
        _SAVES[id(rec)] = (written, path, spec.force)
    elif spec.mode == "serve":
        sink = rr.GrpcServerSink(bind_ip=bind, port=port)
        rec.set_sinks(sink, default_blueprint=blueprint)
        url = sink.uri
        print(f"serving {name} to Rerun at {url}\n  open it: rerun --connect {url}\n  or in a "
              f"browser: https://app.rerun.io/version/{rr.__version__}/?url={url}", file=out)
    elif spec.mode == "connect":
        rec.connect_grpc(spec.target or f"rerun+http://127.0.0.1:{DEFAULT_PORT}/proxy",
                         default_blueprint=blueprint)
    else:  # spawn: a native viewer, needs a display
        rec.spawn(default_blueprint=blueprint)
    rec.send_recording_name(name)
    return rec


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
    if ``ok`` (else its partial file is removed)."""
    if rec is not None:
        rec.flush()
        rec.disconnect()
        saved = _SAVES.pop(id(rec), None)
        if saved is not None:
            written, path, force = saved
            if ok:
                publish(written, path, force=force)
            else:
                written.unlink(missing_ok=True)
