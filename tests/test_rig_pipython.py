"""PI's own client (PIPython 2.11, an optional test dependency in the ``dev`` extra) against
``workbench rig emulate``: the emulator speaks GCS 2.0 as PI's library expects, not only as
our client does. A tap between each client and the emulator records every line both send, so
the test compares the commands themselves (numbers as numbers), not just the answers."""

import contextlib
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

pipython = pytest.importorskip("pipython")

from workbench.rigs.gcs import GcsClient  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent


class Tap:
    """A pty the client opens; every byte is forwarded to the emulator's tty and back, and
    every LF-terminated line the client sends is recorded."""

    def __init__(self, device: Path):
        import tty

        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.tty = os.ttyname(self.slave)
        self.dev = os.open(device, os.O_RDWR | os.O_NOCTTY)
        tty.setraw(self.dev)
        self.sent: list[str] = []
        self._buf = b""
        self._stop = threading.Event()
        self._threads = [threading.Thread(target=self._pump, args=args, daemon=True)
                         for args in ((self.master, self.dev, True),
                                      (self.dev, self.master, False))]
        for t in self._threads:
            t.start()

    def _pump(self, src: int, dst: int, record: bool) -> None:
        import select

        while not self._stop.is_set():  # polled: a closed fd's number is soon reused
            if not select.select([src], [], [], 0.02)[0]:
                continue
            try:
                data = os.read(src, 4096)
            except OSError:
                return
            if record:
                self._buf += data
                while b"\n" in self._buf:
                    line, self._buf = self._buf.split(b"\n", 1)
                    self.sent.append(line.decode("ascii").strip())
            os.write(dst, data)

    def take(self) -> list[str]:
        time.sleep(0.05)  # the last line through the pump
        out, self.sent = self.sent, []
        return out

    def close(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join()
        for fd in (self.master, self.slave, self.dev):
            try:
                os.close(fd)
            except OSError:
                pass


def normal(line: str) -> tuple:
    """A GCS line as (COMMAND, args…) with numeric arguments as floats: ``SVA 1 50`` and
    ``SVA 1 50.000000`` are the same command."""
    def value(tok):
        try:
            return float(tok)
        except ValueError:
            return tok
    parts = line.split()
    return (parts[0].upper(), *(value(t) for t in parts[1:]))


@pytest.fixture(scope="module")
def emulated(tmp_path_factory):
    link = tmp_path_factory.mktemp("pipython") / "pea0"
    proc = subprocess.Popen([sys.executable, "-m", "workbench", "rig", "emulate", "--plant",
                             "p753", "--link", str(link)], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, env={**os.environ, "PYTHONPATH": str(ROOT)})
    for _ in range(1200):  # the emulator imports numba and builds the plant: a loaded machine
        if link.exists() or proc.poll() is not None:
            break
        time.sleep(0.05)
    assert link.exists(), proc.stdout.read1().decode() if proc.poll() is not None else "no pty"
    yield link
    proc.kill()
    proc.wait()


# (what, PIPython's call, our client's call) — the operations the workbench's rig plant uses
OPERATIONS = [
    ("identify", lambda d: d.qIDN(), lambda c: c.identify()),
    ("travel min", lambda d: d.qTMN("1")["1"], lambda c: c.values("TMN?", "1")),
    ("travel max", lambda d: d.qTMX("1")["1"], lambda c: c.values("TMX?", "1")),
    ("open loop", lambda d: d.SVO("1", False), lambda c: c.command("SVO 1 0")),
    ("servo state", lambda d: d.qSVO("1")["1"], lambda c: c.values("SVO?", "1") != 0),
    ("command", lambda d: d.SVA("1", 50.0), lambda c: c.command("SVA 1 50.000000")),
    ("command back", lambda d: d.qSVA("1")["1"], lambda c: c.values("SVA?", "1")),
    ("position", lambda d: d.qPOS("1")["1"], lambda c: c.values("POS?", "1")),
    ("rest", lambda d: d.SVA("1", 0.0), lambda c: c.command("SVA 1 0.000000")),
]


def _session(link: Path, connect, operations):
    """Run ``operations`` through one client behind a tap: [(answer, lines sent)], per op."""
    tap = Tap(link)
    try:
        client = connect(tap.tty)
        tap.take()  # what connecting sent is compared apart
        out = [(op(client), tap.take()) for op in operations]
        return client, out
    finally:
        tap.close()


@contextlib.contextmanager
def pi_device(tty):
    """PIPython over its own pure-Python serial gateway (no PI GCS DLL needed), as its
    README shows: PISerial -> GCSMessages -> GCSCommands, both as context managers (leaving
    GCSCommands unregisters its connection callback, which PIPython keeps for every gateway:
    a device left open would be called when the next one connects)."""
    from pipython.pidevice.gcscommands import GCSCommands
    from pipython.pidevice.gcsmessages import GCSMessages
    from pipython.pidevice.interfaces.piserial import PISerial

    with PISerial(port=str(tty), baudrate=115200) as port:
        with GCSCommands(GCSMessages(port)) as dev:
            yield dev


def test_pipython_and_our_client_send_the_same_commands_and_read_the_same(emulated):
    with contextlib.ExitStack() as stack:
        _, theirs = _session(emulated, lambda tty: stack.enter_context(pi_device(tty)),
                             [op for _, op, _ in OPERATIONS])
    client, ours = _session(emulated, lambda tty: GcsClient(tty),
                            [op for _, _, op in OPERATIONS])
    client.close()
    for (what, _, _), (a_pi, sent_pi), (a_us, sent_us) in zip(OPERATIONS, theirs, ours):
        # both check ERR? after a command; PIPython also after its queries (errcheck)
        core_pi = [normal(s) for s in sent_pi if s.upper() != "ERR?"]
        core_us = [normal(s) for s in sent_us if s.upper() != "ERR?"]
        assert core_pi == core_us, f"{what}: PIPython sent {sent_pi}, we sent {sent_us}"
        if what == "identify":
            assert "emulated (p753)" in a_pi and a_pi.strip() == a_us
        elif what == "position":  # the stage moved between the two sessions' reads
            assert a_pi > 1.0 and a_us > 1.0 and abs(a_pi - a_us) < 0.5
        elif a_pi is not None:
            assert a_pi == pytest.approx(a_us), what
    sets = [i for i, (w, _, _) in enumerate(OPERATIONS) if w in ("open loop", "command", "rest")]
    for i in sets:  # a command is followed by an error check from both clients
        assert "ERR?" in [s.upper() for s in theirs[i][1]] and \
            "ERR?" in [s.upper() for s in ours[i][1]]


def test_pipython_reads_an_emulator_error_as_pis_gcs_error(emulated):
    """Closed loop refuses SVA (error 5): PIPython raises its GCSError with that code."""
    from pipython import GCSError

    tap = Tap(emulated)
    try:
        with pi_device(tap.tty) as dev:
            dev.SVO("1", True)
            with pytest.raises(GCSError) as info:
                dev.SVA("1", 10.0)
            assert info.value.val == 5
            dev.SVO("1", False)
        assert [normal(s) for s in tap.take() if s.upper() != "ERR?"][-3:] == [
            ("SVO", 1.0, 1.0), ("SVA", 1.0, 10.0), ("SVO", 1.0, 0.0)]
    finally:
        tap.close()
