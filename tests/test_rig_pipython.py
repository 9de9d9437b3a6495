"""Optional: PI's own client (PIPython, Python ≥ 3.12, PI's licence) against the emulator —
skipped where it is not installed. It checks that the emulator speaks GCS as PI's library
expects, not only as our client does."""

import threading

import pytest

pipython = pytest.importorskip("pipython")

from workbench.composition import make_plant  # noqa: E402
from workbench.rigs.emulator import Device, PtyServer  # noqa: E402


def test_pipython_identifies_and_moves_the_emulated_stage():
    server = PtyServer(Device(make_plant("p753"), name="p753"), baud=115200)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    with pipython.GCSDevice() as dev:
        dev.ConnectRS232(comport=server.tty, baudrate=115200)
        assert "emulated" in dev.qIDN()
        dev.SVO("1", False)
        dev.SVA("1", 50.0)
        assert abs(dev.qSVA("1")["1"] - 50.0) < 1e-6
        assert dev.qPOS("1")["1"] > 1.0
