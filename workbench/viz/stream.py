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

from workbench.errors import ConfigError

APP_ID = "workbench"
DEFAULT_PORT = 9876


@dataclass(frozen=True)
class ViewerSpec:
    mode: str  # off | save | serve | connect | spawn
    target: str | None = None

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
        path = Path(spec.target)
        path.parent.mkdir(parents=True, exist_ok=True)
        rec.save(str(path), default_blueprint=blueprint)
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


def close(rec: rr.RecordingStream | None) -> None:
    """Flush and finish: a saved file gets its footer only here."""
    if rec is not None:
        rec.flush()
        rec.disconnect()
