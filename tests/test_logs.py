"""Session logs: exact round trip, readable by the plain mcap library, always finished, and
recoverable after a crash."""

import json
import os
import warnings

import numpy as np
import pytest
from conftest import doc_blocks
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.reader import make_reader

from workbench.errors import LogFormatError, OutputExistsError, OutputPathError
from workbench.logs import RecoveredLogWarning, SessionWriter, read_log
from workbench.signals import COMMAND, DISPLACEMENT, T_NS, TRUE_DISPLACEMENT

CHANNELS = (T_NS, COMMAND, DISPLACEMENT, TRUE_DISPLACEMENT)


def blocks(n_blocks=30, size=1000, period=100_000):
    rng = np.random.default_rng(0)
    for b in range(n_blocks):
        t = (b * size + 1 + np.arange(size, dtype=np.int64)) * period
        yield {"t_ns": t, "command": rng.normal(size=size), "displacement": rng.normal(size=size),
               "true_displacement": rng.normal(size=size)}


def write(path, n_blocks=30, **kw):
    data = list(blocks(n_blocks))
    with SessionWriter(path, session={"kind": "test", "rate_hz": 1e4}, force=True,
                       streams={"/samples": CHANNELS}, **kw) as log:
        for block in data:
            log.write("/samples", block)
    return data


def test_round_trip_is_exact(tmp_path):
    data = write(tmp_path / "a.mcap")
    log = read_log(tmp_path / "a.mcap")
    assert log.complete and log.end["status"] == "completed"
    assert log.session["kind"] == "test"
    df = log.frame()
    assert df.columns == ["t_ns", "command", "displacement", "true_displacement"]
    for name in df.columns:
        assert np.array_equal(df[name].to_numpy(), np.concatenate([b[name] for b in data]))
    assert df["t_ns"].dtype.is_integer()
    assert log.units() == {"t_ns": "ns", "command": "V", "displacement": "um",
                           "true_displacement": "um"}


def test_plain_mcap_library_reads_a_finished_log(tmp_path):
    write(tmp_path / "a.mcap")
    with open(tmp_path / "a.mcap", "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary.statistics.message_count > 30
        names = [m.name for m in reader.iter_metadata()]
    assert names == ["workbench.session", "workbench.session_end"]


def test_preview_channel_decodes_with_protobuf(tmp_path):
    data = write(tmp_path / "a.mcap", preview_hz=50.0)
    with open(tmp_path / "a.mcap", "rb") as f:
        reader = make_reader(f)
        decoded = []
        for schema, channel, message in reader.iter_messages(topics=["/preview"]):
            if not decoded:
                fds = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
                pool = descriptor_pool.DescriptorPool()
                for fd in fds.file:
                    pool.Add(fd)
                cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))
            decoded.append(cls.FromString(message.data))
    assert len(decoded) in (150, 151)  # 3 s of samples at 50 Hz
    t = np.concatenate([b["t_ns"] for b in data])
    d = np.concatenate([b["displacement"] for b in data])
    for msg in decoded[:5] + decoded[-5:]:
        assert msg.displacement == d[np.searchsorted(t, msg.t_ns)]


def test_a_log_cut_short_is_read_up_to_its_last_complete_chunk(tmp_path):
    write(tmp_path / "a.mcap", n_blocks=200)  # ~6 chunks
    whole = (tmp_path / "a.mcap").read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(whole[: len(whole) * 2 // 3])
    with pytest.warns(RecoveredLogWarning, match=r"recovered \d+ samples of /samples up to"):
        log = read_log(cut)
    assert not log.complete and log.end is None
    n = log.frame().height
    assert 0 < n < 200_000 and n % 1000 == 0  # whole blocks only
    assert log.session["kind"] == "test"  # the session record is written first


def test_every_exit_path_finishes_the_file(tmp_path):
    for exc, status in ((RuntimeError("boom"), "failed"), (KeyboardInterrupt(), "interrupted")):
        path = tmp_path / f"{status}.mcap"
        with pytest.raises(type(exc)):
            with SessionWriter(path, session={"kind": "test"},
                               streams={"/samples": CHANNELS}) as log:
                log.write("/samples", next(blocks()))
                raise exc
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            result = read_log(path)
        assert result.complete and result.end["status"] == status
        assert result.frame().height == 1000
    assert "boom" in read_log(tmp_path / "failed.mcap").end["error"]


def test_outputs_are_checked_before_anything_is_written(tmp_path):
    write(tmp_path / "a.mcap")
    before = (tmp_path / "a.mcap").read_bytes()
    with pytest.raises(OutputExistsError, match="--force"):
        SessionWriter(tmp_path / "a.mcap", session={}, streams={"/samples": CHANNELS})
    assert (tmp_path / "a.mcap").read_bytes() == before
    (tmp_path / "file").write_text("x")
    with pytest.raises(OutputPathError, match="cannot create the directory"):
        SessionWriter(tmp_path / "file" / "b.mcap", session={}, streams={"/samples": CHANNELS})
    with pytest.raises(OutputPathError, match="is a directory"):
        SessionWriter(tmp_path, session={}, streams={"/samples": CHANNELS})


def test_not_a_log_is_refused_with_its_name(tmp_path):
    (tmp_path / "x.mcap").write_bytes(b"hello, not an mcap file")
    with pytest.raises(LogFormatError, match="x.mcap: not an MCAP session log"):
        read_log(tmp_path / "x.mcap")
    with pytest.raises(LogFormatError, match="no such file"):
        read_log(tmp_path / "missing.mcap")


def test_the_documented_external_writer_produces_a_valid_log(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    exec(compile(doc_blocks("log-format.md")[0], "log-format.md", "exec"), {})
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        log = read_log(tmp_path / "external.mcap")
    assert log.complete and log.session["rate_hz"] == 1000.0
    df = log.frame()
    assert df.height == 5000
    assert np.allclose(df["displacement"].to_numpy(), 0.1 * df["command"].to_numpy())


def test_session_metadata_is_json_in_the_file(tmp_path):
    write(tmp_path / "a.mcap")
    with open(tmp_path / "a.mcap", "rb") as f:
        meta = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
    assert meta["workbench.session"]["format"] == "workbench-session/1"
    assert json.loads(meta["workbench.session"]["session"]) == {"kind": "test", "rate_hz": 1e4}
    assert os.path.getsize(tmp_path / "a.mcap") > 0
