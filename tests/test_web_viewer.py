"""``--viewer web`` / ``view --web``: rerun's bundled web viewer served offline on 127.0.0.1.

The browser test drives headless Chromium through the DevTools protocol with every host but
127.0.0.1 unresolvable, reads back the recording the viewer received (``save_recording`` on the
page's own handle) and checks a screenshot is a rendered page, not the loading screen.
"""

import base64
import io
import json
import os
import shutil
import signal
import socket
import subprocess
import time
import urllib.request
from contextlib import closing, contextmanager
from urllib.parse import urlsplit

import numpy as np
import pytest
import rerun.chunk as rc
from conftest import ROOT, workbench_cmd

from workbench.cli import main
from workbench.logs import read_log
from workbench.viz import network, stream, web

CHROMIUM_FLAGS = [  # the machine notes' probe: no background traffic, software GL
    "--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
    "--ignore-gpu-blocklist", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
    "--host-resolver-rules=MAP * ~NOTFOUND, EXCLUDE 127.0.0.1",
    "--window-size=1000,700"]  # software rasterising: fewer pixels, a faster viewer


@pytest.fixture(scope="module")
def ws(tmp_path_factory):
    root = tmp_path_factory.mktemp("web")
    assert main(["acquire", "--plant", "p753", "--excitation", "multisine", "--duration", "0.3",
                 "--seed", "3", "--out", "runs/a.mcap", "--workspace", str(root)]) == 0
    return root


def _free_pair() -> int:
    """A port whose next port is free too (the page and the stream)."""
    for _ in range(50):
        with closing(socket.socket()) as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        try:
            network.claim("127.0.0.1", port, "", "")
            network.claim("127.0.0.1", port + 1, "", "")
            return port
        except Exception:
            continue
    raise RuntimeError("no two consecutive free ports")


@contextmanager
def _listener(port):
    with closing(socket.socket()) as s:
        s.bind(("127.0.0.1", port))
        s.listen()
        yield


def _refused(capsys, *argv):
    code = main([str(a) for a in argv])
    err = capsys.readouterr().err.strip()
    assert code == 2 and err.startswith("error: ") and "Traceback" not in err
    return err


def test_a_taken_port_is_refused_not_shared(ws, capsys):
    port = _free_pair()
    with _listener(port):
        err = _refused(capsys, "view", "runs/a.mcap", "--web", "--port", port, "--workspace", ws)
        assert f"port {port} on 127.0.0.1 (the viewer page) is in use" in err
        err = _refused(capsys, "view", "runs/a.mcap", "--serve", "--port", port,
                       "--workspace", ws)  # issue 16: it said "serving" and never listened
        assert f"port {port} on 127.0.0.1 (the stream) is in use" in err
        err = _refused(capsys, "acquire", "--duration", "0.1", "--out", "runs/b.mcap",
                       "--viewer", f"web={port - 1}", "--workspace", ws)
        assert f"port {port} on 127.0.0.1 (the stream, one above the page)" in err
    assert not (ws / "runs" / "b.mcap").exists()  # refused before any work


def test_bad_bind_addresses_and_combinations_are_one_line_refusals(ws, capsys):
    err = _refused(capsys, "view", "runs/a.mcap", "--bind", "not.an.address", "--workspace", ws)
    assert "--bind 'not.an.address': not an IP address" in err  # issue 16: was a traceback
    # TEST-NET-1 (RFC 5737) is never a local address; bind() sends nothing
    err = _refused(capsys, "view", "runs/a.mcap", "--web", "--bind", "192.0.2.1",
                   "--workspace", ws)
    assert "--bind 192.0.2.1: no network interface of this machine has that address" in err
    err = _refused(capsys, "trial", "--controller", "pid", "--duration", "0.1", "--out",
                   "runs/c.mcap", "--viewer", "web=99999", "--workspace", ws)
    assert "'99999' is not a port from 1 to 65534" in err
    err = _refused(capsys, "view", "runs/a.mcap", "--save", "x.rrd", "--port", "9000",
                   "--workspace", ws)
    assert "--port is for --web and --serve" in err
    # argparse: --save and --web exclude each other (a usage error, exit 2, no traceback)
    assert main(["view", "runs/a.mcap", "--web", "--save", "x.rrd", "--workspace", str(ws)]) == 2
    assert "not allowed with argument --web" in capsys.readouterr().err


def test_the_page_is_the_bundled_viewer_without_external_fetches():
    assets = web.viewer_assets()
    page = assets["index.html"]
    assert b"re_viewer.js" in page and b"fonts.googleapis" not in page
    assert b"fonts.gstatic" not in page and assets["re_viewer_bg.wasm"][:4] == b"\0asm"
    port = _free_pair()
    server = web.PageServer("127.0.0.1", port, assets, port + 1)
    try:
        base = f"http://127.0.0.1:{port}"
        index = urllib.request.urlopen(f"{base}/?url=x")
        assert index.read() == page  # and the browser may connect to nothing but this machine
        assert f"connect-src 'self' http://*:{port + 1}" in index.headers["Content-Security-Policy"]
        head = urllib.request.urlopen(urllib.request.Request(f"{base}/re_viewer_bg.wasm",
                                                             method="HEAD"))
        assert int(head.headers["Content-Length"]) == len(assets["re_viewer_bg.wasm"])
        with pytest.raises(urllib.error.HTTPError, match="404"):
            urllib.request.urlopen(f"{base}/../../etc/passwd")
    finally:
        server.close()
    network.claim("127.0.0.1", port, "", "")  # released on close


def test_urls_for_every_kind_of_bind():
    assert network.page_url("127.0.0.1", 9090, 9091) == (
        "http://127.0.0.1:9090/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A9091%2Fproxy")
    assert network.stream_url("::1", 9091) == "rerun+http://[::1]:9091/proxy"
    assert network.stream_url("0.0.0.0", 9091) == "rerun+http://127.0.0.1:9091/proxy"
    assert network.page_origins("192.168.1.20", 9090) == ["http://192.168.1.20:9090"]
    assert network.page_origins("0.0.0.0", 9090) == ["http://*:9090"]
    assert network.bind_address("localhost") == "127.0.0.1"
    assert stream.ViewerSpec.parse("web=9190") == stream.ViewerSpec("web", port=9190)
    assert stream.ViewerSpec.parse("serve").port is None


class DevTools:
    """The least of the Chrome DevTools protocol: commands by id, events kept."""

    def __init__(self, ws_url):
        import websocket

        self.ws = websocket.create_connection(ws_url, timeout=180, suppress_origin=True)
        self.next_id, self.events = 0, []

    def __call__(self, method, **params):
        self.next_id += 1
        self.ws.send(json.dumps({"id": self.next_id, "method": method, "params": params}))
        while True:
            msg = json.loads(self.ws.recv())
            if msg.get("id") == self.next_id:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg["result"]
            self.events.append(msg)

    def value(self, expression):
        result = self("Runtime.evaluate", expression=expression, returnByValue=True,
                      awaitPromise=True)
        return result["result"].get("value")


# the recording (or blueprint) the viewer holds, as RRD bytes in base64 (None until it has one)
SAVE_RECORDING = """(() => { const h = window._handle; if (!h) return null;
  let b; try { b = h.save_recording(); } catch (e) { return null; }
  let s = ''; for (let i = 0; i < b.length; i += 0x8000)
    s += String.fromCharCode.apply(null, b.subarray(i, i + 0x8000));
  return btoa(s); })()"""


@contextmanager
def _chromium(tmp_path):
    exe = shutil.which("chromium")
    if exe is None:
        pytest.skip("no chromium on PATH: `apt-get install chromium` (.ci/run installs it)")
    profile = tmp_path / "chrome"
    proc = subprocess.Popen([exe, *CHROMIUM_FLAGS, "--remote-debugging-port=0",
                             f"--user-data-dir={profile}", "about:blank"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        port_file = profile / "DevToolsActivePort"
        for _ in range(300):
            if port_file.exists() and port_file.read_text().strip():
                break
            time.sleep(0.1)
        port = int(port_file.read_text().split()[0])
        targets = json.load(urllib.request.urlopen(f"http://127.0.0.1:{port}/json"))
        page = next(t for t in targets if t.get("type") == "page")
        yield DevTools(page["webSocketDebuggerUrl"])
    finally:
        proc.kill()
        proc.wait()


def _serve_web(ws, port):
    proc = subprocess.Popen(workbench_cmd("view", "runs/a.mcap", "--web", "--port", port,
                                          "--workspace", ws),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env={**os.environ, "PYTHONPATH": str(ROOT)})
    lines = []
    for line in proc.stdout:
        lines.append(line)
        if line.startswith("serving until Ctrl-C"):
            break
    url = next((w for line in lines for w in line.split() if w.startswith("http://")), None)
    assert url, "".join(lines)
    return proc, url


ENTITIES = {"/signals/command", "/signals/displacement", "/loop/hysteresis", "/metadata"}
DISPLACEMENT = "/signals/displacement:Scalars:scalars"


def _received(dev, tmp_path, samples, deadline):
    """Poll until the viewer holds the whole session; return the entity paths and the
    displacement samples of the last recording it held. The deadline is generous: a viewer
    rasterised in software on a loaded 2-core machine took 25–70 s (load average 10)."""
    paths, got = set(), 0
    while time.monotonic() < deadline:
        encoded = dev.value(SAVE_RECORDING)
        if encoded:
            path = tmp_path / "received.rrd"
            path.write_bytes(base64.b64decode(encoded))
            try:
                store = rc.RrdReader(str(path)).store().stream().collect()
            except ValueError as exc:  # early on the viewer holds the blueprint alone
                if "No recording store" not in str(exc):
                    raise
                time.sleep(2)
                continue
            paths = set(store.schema().entity_paths())
            if ENTITIES <= paths:
                df = store.reader(index="sample", contents="/signals/displacement").to_pandas()
                got = int(df[DISPLACEMENT].notna().sum())
                if got == samples:
                    break
        time.sleep(2)  # each look encodes the recording on the page's busy main thread
    return paths, got


def _view_names(dev, tmp_path) -> set[str]:
    """The view titles of the blueprint the viewer has active."""
    path = tmp_path / "active.rbl"
    path.write_bytes(base64.b64decode(dev.value(SAVE_RECORDING.replace("save_recording",
                                                                       "save_blueprint"))))
    reader = rc.RrdReader(str(path))
    store = reader.store(store=reader.blueprints()[0]).stream().collect()
    names = set()
    for entity in store.schema().entity_paths():
        col = f"{entity}:ViewBlueprint:display_name"
        if entity.startswith("/view/") and entity.count("/") == 2:
            df = store.reader(index="blueprint", contents=entity).to_pandas()
            names |= {v[0] for v in df[col].dropna()} if col in df else set()
    return names


def test_a_browser_renders_the_session_offline(ws, tmp_path):
    with _chromium(tmp_path) as dev:
        port = _free_pair()
        proc, url = _serve_web(ws, port)
        try:
            assert urlsplit(url).hostname == "127.0.0.1" and urlsplit(url).port == port
            dev("Network.enable")
            dev("Page.navigate", url=url)
            samples = len(read_log(ws / "runs" / "a.mcap").frame())
            paths, got = _received(dev, tmp_path, samples, time.monotonic() + 240)
            views = _view_names(dev, tmp_path)
            png = base64.b64decode(dev("Page.captureScreenshot", format="png")["data"])
        finally:
            proc.send_signal(signal.SIGINT)  # Ctrl-C stops both servers
            out, _ = proc.communicate(timeout=30)
    assert ENTITIES <= paths and got == samples, (paths, got, samples)  # the whole session
    assert {"reference and displacement", "command", "session"} <= views, views  # its layout
    assert any(v.startswith("hysteresis loop") for v in views), views
    assert proc.returncode == 0, out
    network.claim("127.0.0.1", port, "", "")
    network.claim("127.0.0.1", port + 1, "", "")
    urls = [urlsplit(e["params"]["request"]["url"]) for e in dev.events
            if e.get("method") == "Network.requestWillBeSent"]
    hosts = {u.hostname for u in urls if u.scheme not in ("data", "blob")}
    assert hosts == {"127.0.0.1"}, hosts  # nothing asked of any other host
    _assert_rendered(png)


def _assert_rendered(png: bytes) -> None:
    """Not blank, not the dark loading page, not the empty welcome screen: rerun's UI is
    grey, so coloured pixels are the plotted series and the loop (3 % of the frame at
    1400 × 757, as the web check shoots it; the welcome screen has 0.4 %, the loading page 0)."""
    from PIL import Image

    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=float)
    luma = img @ np.array([0.299, 0.587, 0.114])
    saturation = img.max(axis=2) - img.min(axis=2)
    assert img.shape[1] == 1000 and luma.std() > 15, (img.shape, luma.std())
    assert (saturation > 60).mean() > 0.015, (saturation > 60).mean()
