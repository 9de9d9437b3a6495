"""The web viewer bundled in the rerun-sdk wheel, served from this process, offline.

Why not ``rr.serve_web_viewer``: in rerun 0.41 it listens on 0.0.0.0 whatever the caller
wants and cannot be stopped, and the page it serves links fonts.googleapis.com. Instead the
page's files are read once from the wheel's own ``rerun`` binary — run on 127.0.0.1 only, on a
free port, for about a second, with its usage analytics switched off in a private config
folder (it would otherwise report serving the Wasm to rerun's analytics host) — and served by a
small HTTP server bound where ``--bind`` says, with the external font links taken out of the
page. Nothing is fetched from outside this machine, and nothing listens beyond ``--bind``.
"""

from __future__ import annotations

import functools
import os
import re
import socket
import subprocess
import sys
import tempfile
import threading
import time
import urllib.error
import urllib.request
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

from workbench.errors import ConfigError, WorkbenchError
from workbench.viz import network

DEFAULT_PAGE_PORT = 9090
# path -> content type; the page loads the first three, the browser asks for the icons
ASSETS = {"index.html": "text/html; charset=utf-8", "re_viewer.js": "text/javascript",
          "re_viewer_bg.wasm": "application/wasm", "favicon.ico": "image/x-icon",
          "apple-touch-icon.png": "image/png"}
REQUIRED = ("index.html", "re_viewer.js", "re_viewer_bg.wasm")
# <link rel="preconnect" href="https://fonts.googleapis.com" /> and the stylesheet: the page
# falls back to sans-serif; the viewer itself draws with fonts compiled into the Wasm
_EXTERNAL_FONTS = re.compile(rb"<link\b[^>]*?https://fonts\.(?:googleapis|gstatic)\.com[^>]*>",
                             re.S)


def rerun_binary() -> Path:
    """The ``rerun`` executable shipped in the rerun-sdk wheel (package ``rerun_cli``)."""
    import rerun_cli

    exe = Path(rerun_cli.__file__).with_name("rerun")
    if not exe.is_file():
        raise WorkbenchError(f"the rerun-sdk wheel has no viewer binary at {exe}; reinstall "
                             "it: pip install --force-reinstall 'rerun-sdk>=0.41,<0.42'")
    return exe


@functools.cache
def viewer_assets() -> dict[str, bytes]:
    """The web viewer's files, read from the bundled binary (about 43 MB, once a process).

    Returns
    -------
    dict
        asset path (``index.html``, ``re_viewer.js``, ``re_viewer_bg.wasm``, icons) -> bytes,
        ``index.html`` without its links to external fonts.
    """
    exe = str(rerun_binary())
    with tempfile.TemporaryDirectory(prefix="workbench-rerun-") as home:
        env = {**os.environ, "XDG_CONFIG_HOME": f"{home}/config", "XDG_DATA_HOME": f"{home}/data",
               "XDG_CACHE_HOME": f"{home}/cache"}
        try:
            assets = _read_assets(exe, env)
        except (OSError, subprocess.SubprocessError) as exc:
            raise WorkbenchError(f"could not run the bundled rerun binary {exe} to read the web "
                                 f"viewer: {exc}") from None
    missing = [p for p in REQUIRED if not assets.get(p)]
    if missing:
        raise WorkbenchError(f"the bundled rerun viewer served no {', '.join(missing)}; is "
                             "rerun-sdk 0.41 installed whole?")
    assets["index.html"] = _EXTERNAL_FONTS.sub(b"", assets["index.html"])
    return {p: b for p, b in assets.items() if b}


def _read_assets(exe: str, env: dict) -> dict[str, bytes]:
    subprocess.run([exe, "analytics", "disable"], env=env, capture_output=True, timeout=30,
                   check=True)
    port = _free_loopback_port()
    # a stream URL on the command line: the binary serves the page only, no gRPC server
    proc = subprocess.Popen([exe, "--serve-web", "--bind", network.LOOPBACK, "--web-viewer-port",
                             str(port), "rerun+http://127.0.0.1:1/proxy"],
                            env=env, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)
    try:
        _wait_listening(proc, port)
        return {path: _get(port, path) for path in ASSETS}
    finally:
        proc.kill()
        proc.wait()


def _free_loopback_port() -> int:
    with socket.socket() as s:
        s.bind((network.LOOPBACK, 0))
        return s.getsockname()[1]


def _wait_listening(proc: subprocess.Popen, port: int, timeout_s: float = 20.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            err = proc.stderr.read().decode(errors="replace").strip().splitlines()
            raise WorkbenchError("the bundled rerun binary stopped before serving the web "
                                 f"viewer: {err[-1] if err else f'exit {proc.returncode}'}")
        try:
            socket.create_connection((network.LOOPBACK, port), timeout=0.2).close()
            return
        except OSError:
            time.sleep(0.05)
    raise WorkbenchError(f"the bundled rerun binary did not serve the web viewer within "
                         f"{timeout_s:.0f} s")


def _get(port: int, path: str) -> bytes:
    try:
        with urllib.request.urlopen(f"http://{network.LOOPBACK}:{port}/{path}", timeout=30) as r:
            return r.read()
    except urllib.error.HTTPError:  # an icon this rerun version does not ship
        return b""


class PageServer:
    """The viewer page on ``bind:port``, served from memory on a daemon thread.

    Parameters
    ----------
    bind : an IP literal (`network.bind_address`).
    port : TCP port; `network.claim` it first for a one-line refusal.
    assets : path -> bytes, as `viewer_assets` returns.
    stream_port : the gRPC stream's port, the one other place the page may connect to.
    """

    def __init__(self, bind: str, port: int, assets: dict[str, bytes], stream_port: int):
        server_class = _V6Server if ":" in bind else _Server
        try:
            self.httpd = server_class((bind, port), _handler(assets, content_policy(stream_port)))
        except OSError as exc:  # taken between the claim and now
            raise ConfigError(network.refusal(exc, bind, port, "the viewer page",
                                               "--viewer web=PORT")) from None
        self.thread = threading.Thread(target=self.httpd.serve_forever, args=(0.05,),
                                       name="viewer-page", daemon=True)
        self.thread.start()

    def close(self) -> None:
        """Stop listening (returns once the port is released)."""
        self.httpd.shutdown()
        self.httpd.server_close()
        self.thread.join(timeout=5)


class _Server(ThreadingHTTPServer):
    request_queue_size = 64  # a browser opens several connections at once

    def handle_error(self, request, client_address):
        """A browser that goes away mid-transfer (a reload, a closed tab) is no error."""
        if not isinstance(sys.exc_info()[1], ConnectionError):
            super().handle_error(request, client_address)


class _V6Server(_Server):
    address_family = socket.AF_INET6


def content_policy(stream_port: int) -> str:
    """The page may load and connect to this server and the stream's port only.

    The viewer's Wasm asks api.github.com for the latest release, tel.rerun.io for usage
    analytics and app.rerun.io for its examples on start; a browser that reaches the internet
    (a colleague's desktop through an SSH tunnel) would send them. The browser blocks them."""
    return ("default-src 'self' blob: data:; "
            "script-src 'self' 'unsafe-inline' 'wasm-unsafe-eval'; style-src 'self' "
            f"'unsafe-inline'; connect-src 'self' http://*:{stream_port}")


def _handler(assets: dict[str, bytes], csp: str) -> type[BaseHTTPRequestHandler]:
    class Handler(BaseHTTPRequestHandler):
        server_version = "workbench-viewer"

        def do_GET(self):  # noqa: N802 (http.server's naming)
            self._answer(body=True)

        def do_HEAD(self):  # noqa: N802
            self._answer(body=False)

        def _answer(self, body: bool) -> None:
            path = self.path.split("?", 1)[0].split("#", 1)[0].lstrip("/") or "index.html"
            data = assets.get(path)
            if data is None:
                self.send_error(404)
                return
            self.send_response(200)
            self.send_header("Content-Type", ASSETS[path])
            self.send_header("Content-Length", str(len(data)))
            self.send_header("Cache-Control", "no-cache")  # a rerun upgrade changes them
            if path == "index.html":
                self.send_header("Content-Security-Policy", csp)
            self.end_headers()
            if body:
                self.wfile.write(data)

        def log_message(self, format, *args):  # noqa: A002 — quiet: the terminal is the user's
            pass

    return Handler
