"""Crash consistency: ``kill -9`` a fast and a ``--realtime`` acquisition and trial.

Each of the four runs is observed at 20 random instants: 19 times the file is copied as it
stands — exactly what a ``kill -9`` at that instant would leave, since the writer only appends
and a killed process's written bytes stay in the OS — and at the 20th the process is killed.
Every one of the 80 files must read back every complete chunk (counted by mcap's record parsers
and protobuf, not by the workbench), say how much it lost, and never read as completed. Run
together, the four cost about their process starts (a trial's imports torch today, through
workbench.models) and 1.5 s of running each.
"""

import os
import subprocess
import sys
import threading
import time
import warnings

import numpy as np
import pytest
from conftest import ROOT
from mcap_truth import chunks_of

from workbench.cli.logs import describe
from workbench.logs import partial_path, read_log
from workbench.logs.writer import CHUNK_SAMPLES

PID = ("--controller", "pid", "--set", "kp=0.5", "--set", "ki=2000", "--set", "kd=0")
RUNS = {
    "acquire": ("acquire", "--excitation", "multisine", "--duration", "600", "--settle", "0"),
    "acquire-realtime": ("acquire", "--excitation", "multisine", "--duration", "600",
                         "--settle", "0", "--realtime"),
    "trial": ("trial", "--plant", "p753", *PID, "--reference", "sine", "--frequency", "10",
              "--amplitude", "2", "--offset", "4", "--duration", "600"),
    "trial-realtime": ("trial", "--plant", "p753", *PID, "--reference", "sine", "--frequency",
                       "10", "--amplitude", "2", "--offset", "4", "--duration", "600",
                       "--realtime"),
}
INSTANTS = 20
WINDOW_S = 1.5  # the instants fall within this much wall-clock time after the first chunk


def _observe(name, args, folder, seed, results):
    """Run ``workbench ARGS``; copy its log at 19 random instants, kill -9 it at the 20th."""
    target = folder / f"{name}.mcap"
    log = partial_path(target)
    proc = subprocess.Popen([sys.executable, "-m", "workbench", *args, "--seed", "1", "--out",
                             target], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            env={**os.environ, "PYTHONPATH": str(ROOT)})
    try:
        deadline = time.monotonic() + 120
        while not (log.exists() and chunks_of(log.read_bytes())):  # its first chunk is out
            assert proc.poll() is None, f"{name} ended early: {proc.stderr.read()[-500:]}"
            assert time.monotonic() < deadline, f"{name} wrote nothing in 120 s"
            time.sleep(0.02)
        rng = np.random.default_rng(seed)
        start = time.monotonic()
        snapshots = []
        for at in np.sort(rng.uniform(0, WINDOW_S, INSTANTS)):
            time.sleep(max(0.0, start + at - time.monotonic()))
            if len(snapshots) == INSTANTS - 1:
                break
            snapshots.append(log.read_bytes())
        assert proc.poll() is None, f"{name} finished before it could be killed"
        proc.kill()
        proc.wait(timeout=30)
        results[name] = (snapshots, log.read_bytes(), log)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


@pytest.fixture(scope="module")
def crashes(tmp_path_factory):
    folder = tmp_path_factory.mktemp("crash")
    results = {}
    threads = [threading.Thread(target=_observe, args=(name, args, folder, seed, results))
               for seed, (name, args) in enumerate(RUNS.items())]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=300)
    assert set(results) == set(RUNS), f"runs that failed to be observed: {set(RUNS) - set(results)}"
    return results, folder


@pytest.mark.parametrize("name", list(RUNS))
def test_a_log_killed_at_any_instant_keeps_every_complete_chunk(crashes, name):
    results, folder = crashes
    snapshots, final, killed = results[name]
    chunks = chunks_of(final)
    assert chunks and max(n for _, n in chunks) <= CHUNK_SAMPLES  # bounded, whatever the pace
    files = [(folder / f"{name}-{k}.mcap", s) for k, s in enumerate(snapshots)]
    files.append((killed, final))
    recovered = []
    for path, data in files:
        assert final[:len(data)] == data  # append-only: each snapshot is what a kill leaves
        if path != killed:
            path.write_bytes(data)
        expected = sum(n for end, n in chunks if end <= len(data))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            log = read_log(path)
        assert log.status == "truncated" and not log.complete, path.name
        got = log.frame().height if "/samples" in log.topics else 0
        assert got == expected, f"{path.name}: {got} samples read, {expected} in complete chunks"
        last_chunk_end = max([e for e, _ in chunks if e <= len(data)] + [0])
        assert 0 <= log.loss["unread_bytes"] <= len(data) - last_chunk_end  # the loss, told
        recovered.append(got)
    assert recovered[-1] > 0 and recovered == sorted(recovered)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        info = describe(killed)  # what `workbench logs info --json` prints
    assert info["status"] == "truncated" and info["complete"] is False
    assert "recovered" in info["recovery"] and info["loss"]["unread_bytes"] >= 0
    assert not (folder / f"{name}.mcap").exists()  # a killed session never takes the name
