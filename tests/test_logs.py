"""Session logs: exact round trip, standard protobuf on every channel, an anti-aliased preview,
bounded chunks, always finished, in place only on success, recoverable after a crash, and the
format-1 logs still read."""

import json
import os
import sys
import warnings

import numpy as np
import pytest
from conftest import doc_blocks
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.reader import make_reader
from mcap.writer import Writer
from mcap_protobuf.decoder import DecoderFactory

from workbench.errors import LogFormatError, OutputExistsError, OutputPathError
from workbench.logs import (PartialLogWarning, RecoveredLogWarning, SessionWriter, partial_path,
                            read_log)
from workbench.logs.blocks import BlockLayout, decode_block, descriptor_set, encode_block, varint
from workbench.logs.format import columns_for, field_names
from workbench.logs.writer import CHUNK_BYTES, CHUNK_SAMPLES
from workbench.signals import COMMAND, DISPLACEMENT, T_NS, TRUE_DISPLACEMENT, Channel, Role

CHANNELS = (T_NS, COMMAND, DISPLACEMENT, TRUE_DISPLACEMENT)


def blocks(n_blocks=30, size=1000, period=100_000):
    rng = np.random.default_rng(0)
    for b in range(n_blocks):
        t = (b * size + 1 + np.arange(size, dtype=np.int64)) * period
        yield {"t_ns": t, "command": rng.normal(size=size), "displacement": rng.normal(size=size),
               "true_displacement": rng.normal(size=size)}


def write(path, n_blocks=30, size=1000, channels=CHANNELS, **kw):
    data = list(blocks(n_blocks, size))
    with SessionWriter(path, session={"kind": "test", "rate_hz": 1e4}, force=True,
                       streams={"/samples": channels}, **kw) as log:
        for block in data:
            log.write("/samples", block)
    return data


def decoded(path, topic):
    """Every message of ``topic`` decoded by mcap-protobuf-support, no workbench code."""
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        return [m for _, _, _, m in reader.iter_decoded_messages(topics=[topic])]


def test_round_trip_is_exact(tmp_path):
    data = write(tmp_path / "a.mcap")
    log = read_log(tmp_path / "a.mcap")
    assert log.complete and log.status == "completed" and log.end["status"] == "completed"
    assert log.session["kind"] == "test"
    df = log.frame()
    assert df.columns == ["t_ns", "command", "displacement", "true_displacement"]
    for name in df.columns:
        assert np.array_equal(df[name].to_numpy(), np.concatenate([b[name] for b in data]))
    assert df["t_ns"].dtype.is_integer()
    assert log.units() == {"t_ns": "ns", "command": "V", "displacement": "um",
                           "true_displacement": "um"}


def test_samples_decode_without_the_workbench_and_names_survive(tmp_path):
    odd = (T_NS, COMMAND, Channel("ctl.cost", "um2", Role.STATE, "a controller's cost"),
           Channel("ctl_cost", "um2", Role.STATE, "a name the first one maps onto"))
    n = 3000
    t = np.arange(1, n + 1, dtype=np.int64) * 100_000
    rng = np.random.default_rng(1)
    cols = {"t_ns": t, "command": rng.normal(size=n), "ctl.cost": rng.normal(size=n),
            "ctl_cost": rng.normal(size=n)}
    with SessionWriter(tmp_path / "a.mcap", session={}, streams={"/samples": odd}) as log:
        log.write("/samples", cols)
    with open(tmp_path / "a.mcap", "rb") as f:
        summary = make_reader(f).get_summary()
    for schema in summary.schemas.values():  # protobuf identifiers only: the pool accepts them
        assert schema.encoding == "protobuf"
        pool = descriptor_pool.DescriptorPool()
        for fd in descriptor_pb2.FileDescriptorSet.FromString(schema.data).file:
            pool.Add(fd)
    messages = decoded(tmp_path / "a.mcap", "/samples")
    field = {c["name"]: c["field"] for c in json.loads(
        next(c for c in summary.channels.values() if c.topic == "/samples")
        .metadata["workbench.columns"])}
    assert field == {"t_ns": "t_ns", "command": "command", "ctl.cost": "ctl_cost",
                     "ctl_cost": "ctl_cost_2"}
    for name, values in cols.items():
        got = np.concatenate([np.array(getattr(m, field[name])) for m in messages])
        assert np.array_equal(got, values)
    assert read_log(tmp_path / "a.mcap").frame().columns == list(cols)  # names as given


def test_field_names_are_protobuf_identifiers_and_one_to_one():
    names = ["t_ns", "ctl.cost", "ctl_cost", "ctlCost", "1st", "µm", "a__b", "a_b", ""]
    fields = field_names(names)
    assert len(set(fields)) == len(fields)
    assert all(f.isidentifier() and f.isascii() for f in fields)
    file = descriptor_pb2.FileDescriptorProto(name="t.proto", package="t", syntax="proto3")
    msg = file.message_type.add(name="M")
    for k, f in enumerate(fields, start=1):
        msg.field.add(name=f, number=k, type=descriptor_pb2.FieldDescriptorProto.TYPE_DOUBLE,
                      label=descriptor_pb2.FieldDescriptorProto.LABEL_REPEATED)
    descriptor_pool.DescriptorPool().Add(file)  # no name or JSON-name conflict


def test_the_block_reader_follows_protobuf_not_just_our_writer():
    layout = BlockLayout.of(columns_for(CHANNELS))
    pool = descriptor_pool.DescriptorPool()
    pool.Add(descriptor_pb2.FileDescriptorSet.FromString(descriptor_set(layout.columns)).file[0])
    cls = message_factory.GetMessageClass(pool.FindMessageTypeByName("workbench.SampleBlock"))
    block = next(blocks(size=7))
    msg = cls(**{c.field: block[c.name] for c in layout.columns})
    ours = encode_block(layout, block)
    assert cls.FromString(ours) == msg  # what we write, protobuf reads
    for data in (msg.SerializeToString(), ours):
        got = decode_block(layout, data, where="x")
        assert all(np.array_equal(g, block[c.name]) for g, c in zip(got, layout.columns))
    # reordered fields, a packed run split in two, unpacked elements, an unknown varint field
    t = block["t_ns"].tobytes()
    odd = (b"\x12" + varint(56) + block["command"].tobytes()
           + b"\x0a" + varint(24) + t[:24] + b"\xa0\x01\x05"
           + b"".join(b"\x09" + t[k:k + 8] for k in range(24, 56, 8))
           + b"\x1a" + varint(56) + block["displacement"].tobytes()
           + b"\x22" + varint(56) + block["true_displacement"].tobytes())
    parsed = cls.FromString(odd)
    parsed.DiscardUnknownFields()
    assert parsed == msg  # protobuf agrees that this is the same message
    got = decode_block(layout, odd, where="x")
    assert all(np.array_equal(g, block[c.name]) for g, c in zip(got, layout.columns))
    short = b"\x0a" + varint(56) + t + b"\x12" + varint(48) + block["command"][:6].tobytes()
    with pytest.raises(LogFormatError, match="x: column 'command' has 6 values in a block of 7"):
        decode_block(layout, short, where="x")
    with pytest.raises(LogFormatError, match="claims 56 bytes"):
        decode_block(layout, ours[:40], where="x")


def test_preview_is_the_window_mean_and_does_not_alias(tmp_path):
    """A 100 Hz sine previewed at 100 Hz: the mean of each 10 ms window is the offset (first
    samples would show a constant off it by the sine's phase), and slow signals pass."""
    n, rate = 20_000, 10_000
    t = np.arange(n, dtype=np.int64) * 100_000
    fast = 3.0 + 2.0 * np.sin(2 * np.pi * 100 * t * 1e-9 + 0.7)
    slow = np.sin(2 * np.pi * 1.0 * t * 1e-9)
    with SessionWriter(tmp_path / "p.mcap", session={}, streams={"/samples": CHANNELS[:3]},
                       preview_hz=100.0) as log:
        for s in range(0, n, 731):  # blocks that straddle the preview windows
            log.write("/samples", {"t_ns": t[s:s + 731], "command": fast[s:s + 731],
                                   "displacement": slow[s:s + 731]})
    msgs = decoded(tmp_path / "p.mcap", "/preview")
    assert len(msgs) == n // (rate // 100)
    got_t = np.array([m.t_ns for m in msgs])
    assert np.array_equal(got_t, np.arange(len(msgs)) * 10_000_000 + 4_950_000)  # centres
    assert np.allclose([m.command for m in msgs], 3.0, atol=1e-9)  # no alias of the sine
    means = slow.reshape(-1, 100).mean(axis=1)
    assert np.allclose([m.displacement for m in msgs], means, rtol=0, atol=1e-12)
    assert np.max(np.abs(means - np.sin(2 * np.pi * got_t * 1e-9))) < 1e-3  # slow: passes


def test_chunks_are_bounded_in_samples_and_bytes_whatever_the_block(tmp_path):
    wide = (T_NS,) + tuple(Channel(f"c{i}", "V", Role.STATE, "") for i in range(80))
    n = 20_000
    cols = {"t_ns": np.arange(1, n + 1, dtype=np.int64) * 100_000}  # 10 kHz: 200 previews
    cols.update({c.name: np.full(n, float(i)) for i, c in enumerate(wide[1:])})
    for channels, name in ((CHANNELS, "narrow"), (wide, "wide")):
        path = tmp_path / f"{name}.mcap"
        with SessionWriter(path, session={}, streams={"/samples": channels}) as log:
            log.write("/samples", {c.name: (cols[c.name] if c.name in cols else
                                            np.zeros(n)) for c in channels})  # one big block
        with open(path, "rb") as f:
            reader = make_reader(f, decoder_factories=[DecoderFactory()])
            indexes = reader.get_summary().chunk_indexes
            per_chunk = [0] * len(indexes)
            for _, _, message, m in reader.iter_decoded_messages(topics=["/samples"]):
                k = next(i for i, c in enumerate(indexes)
                         if c.message_start_time <= message.log_time <= c.message_end_time)
                per_chunk[k] += len(m.t_ns)
        assert sum(per_chunk) == n and max(per_chunk) <= CHUNK_SAMPLES
        assert max(c.uncompressed_size for c in indexes) <= CHUNK_BYTES  # preview included
        assert read_log(path).frame().height == n


def test_the_end_record_follows_the_last_chunk(tmp_path):
    write(tmp_path / "a.mcap")
    with open(tmp_path / "a.mcap", "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        names = [m.name for m in reader.iter_metadata()]
    assert names == ["workbench.session", "workbench.session_end"]
    end = next(i for i in summary.metadata_indexes if i.name == "workbench.session_end")
    last = max(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
    assert end.offset > last.chunk_start_offset + last.chunk_length
    assert summary.statistics.message_count > 30


def test_a_log_cut_short_is_read_up_to_its_last_complete_chunk(tmp_path):
    write(tmp_path / "a.mcap", n_blocks=200)  # ~100 chunks
    whole = (tmp_path / "a.mcap").read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(whole[: len(whole) * 2 // 3])
    with pytest.warns(RecoveredLogWarning, match=r"recovered \d+ samples of /samples up to"):
        log = read_log(cut)
    assert not log.complete and log.end is None and log.status == "truncated"
    n = log.frame().height
    assert 0.6 * 200_000 < n < 200_000 and n % 1000 == 0  # whole blocks, all but one chunk
    assert log.session["kind"] == "test"  # the session record is written first
    assert log.loss["unread_bytes"] > 0
    cut.write_bytes(whole[:-3])  # inside the closing magic: the end record is there
    with pytest.warns(RecoveredLogWarning, match="session_end"):
        log = read_log(cut)
    assert log.status == "truncated" and log.frame().height == 30_000 * 200 // 30


@pytest.mark.parametrize("compression", ["zstd", "lz4", ""])
def test_a_chunk_whose_bytes_changed_is_refused_not_read(tmp_path, compression):
    """zstd chunks are checked by the frame's own checksum (their CRC is left 0), the others
    by the chunk's CRC-32: a flipped bit in a payload is never read as data."""
    write(tmp_path / "a.mcap", n_blocks=4, compression=compression)
    whole = bytearray((tmp_path / "a.mcap").read_bytes())
    with open(tmp_path / "a.mcap", "rb") as f:
        chunk = make_reader(f).get_summary().chunk_indexes[0]
    with open(tmp_path / "a.mcap", "rb") as f:
        f.seek(chunk.chunk_start_offset + 9 + 24)
        crc = int.from_bytes(f.read(4), "little")
    assert (crc == 0) == (compression == "zstd")
    whole[chunk.chunk_start_offset + chunk.chunk_length // 2] ^= 0x10
    (tmp_path / "b.mcap").write_bytes(bytes(whole))
    with pytest.warns(RecoveredLogWarning, match=r"chunk at byte \d+ (fails its CRC|does not "
                      r"decompress \(ZstdError: .*checksum)"):
        log = read_log(tmp_path / "b.mcap")
    assert log.frame().height == 0 and log.status == "truncated"  # nothing after it is trusted


def test_every_exit_path_finishes_the_file_and_only_success_takes_the_name(tmp_path):
    for exc, status in ((RuntimeError("boom"), "failed"), (KeyboardInterrupt(), "interrupted")):
        path = tmp_path / f"{status}.mcap"
        with pytest.raises(type(exc)), pytest.warns(PartialLogWarning, match=status):
            with SessionWriter(path, session={"kind": "test"},
                               streams={"/samples": CHANNELS}) as log:
                log.write("/samples", next(blocks()))
                raise exc
        assert not path.exists()
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            result = read_log(partial_path(path))
        assert result.complete and result.status == status
        assert result.frame().height == 1000
    assert "boom" in read_log(tmp_path / "failed.partial.mcap").end["error"]
    with SessionWriter(tmp_path / "d.mcap", session={}, streams={"/samples": CHANNELS}) as log:
        log.write("/samples", next(blocks()))
        log.close("diverged", reason="the detector stopped it")  # a result: it takes the name
    assert read_log(tmp_path / "d.mcap").status == "diverged"
    assert not partial_path(tmp_path / "d.mcap").exists()


def test_a_failing_forced_session_leaves_the_old_log_byte_for_byte(tmp_path):
    write(tmp_path / "a.mcap")
    before = (tmp_path / "a.mcap").read_bytes()
    with pytest.raises(ValueError), pytest.warns(PartialLogWarning, match="left as it was"):
        with SessionWriter(tmp_path / "a.mcap", session={}, force=True,
                           streams={"/samples": CHANNELS}) as log:
            log.write("/samples", next(blocks()))
            raise ValueError("nan amplitude")
    assert (tmp_path / "a.mcap").read_bytes() == before
    assert read_log(tmp_path / "a.partial.mcap").status == "failed"
    # an unfinished session's log blocks a new session without --force, and names itself
    (tmp_path / "a.mcap").unlink()
    with pytest.raises(OutputExistsError, match=r"a\.partial\.mcap exists: the log of an "
                                                r"earlier session .*--force"):
        SessionWriter(tmp_path / "a.mcap", session={}, streams={"/samples": CHANNELS})
    write(tmp_path / "a.mcap")  # --force replaces it
    assert not (tmp_path / "a.partial.mcap").exists() and read_log(tmp_path / "a.mcap").complete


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
    with pytest.raises(LogFormatError, match="first channel must be t_ns"):
        SessionWriter(tmp_path / "c.mcap", session={}, streams={"/samples": CHANNELS[1:]})
    assert not (tmp_path / "c.mcap").exists() and not (tmp_path / "c.partial.mcap").exists()


def test_not_a_log_is_refused_with_its_name(tmp_path):
    (tmp_path / "x.mcap").write_bytes(b"hello, not an mcap file")
    with pytest.raises(LogFormatError, match="x.mcap: not an MCAP session log"):
        read_log(tmp_path / "x.mcap")
    with pytest.raises(LogFormatError, match="no such file"):
        read_log(tmp_path / "missing.mcap")


def test_the_documented_external_writer_produces_a_valid_log(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    block = next(b for b in doc_blocks("log-format.md") if '"external.mcap"' in b)
    exec(compile(block, "log-format.md", "exec"), {})
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        log = read_log(tmp_path / "external.mcap")
    assert log.complete and log.session["rate_hz"] == 1000.0
    df = log.frame()
    assert df.height == 5000
    assert np.allclose(df["displacement"].to_numpy(), 0.1 * df["command"].to_numpy())
    assert len(decoded(tmp_path / "external.mcap", "/samples")) == 10  # standard protobuf


def test_format_1_logs_are_still_read(tmp_path):
    """A log as the workbench wrote it before protobuf blocks (x-workbench-columns)."""
    t = np.arange(1, 2001, dtype=np.int64) * 1_000_000
    u = np.sin(t * 1e-9)
    with open(tmp_path / "old.mcap", "wb") as f:
        w = Writer(f)
        w.start(profile="workbench", library="workbench 0.0")
        w.add_metadata("workbench.session", {"format": "workbench-session/1",
                                             "session": json.dumps({"kind": "acquisition"})})
        cols = [{"name": "t_ns", "dtype": "<i8", "unit": "ns", "role": "time"},
                {"name": "command", "dtype": "<f8", "unit": "V", "role": "command"}]
        sid = w.register_schema("workbench.SampleBlock", "x-workbench-columns", json.dumps(
            {"format": "x-workbench-columns/1", "layout": "column-major",
             "columns": cols}).encode())
        cid = w.register_channel("/samples", "x-workbench-columns", sid)
        for s in range(0, 2000, 500):
            w.add_message(cid, log_time=int(t[s]), publish_time=int(t[s]),
                          data=t[s:s + 500].tobytes() + u[s:s + 500].tobytes())
        w.add_metadata("workbench.session_end", {"status": "completed", "summary": "{}"})
        w.finish()
    log = read_log(tmp_path / "old.mcap")
    assert log.status == "completed" and log.units() == {"t_ns": "ns", "command": "V"}
    assert np.array_equal(log.frame()["command"].to_numpy(), u)


def test_session_metadata_is_json_in_the_file(tmp_path):
    write(tmp_path / "a.mcap")
    with open(tmp_path / "a.mcap", "rb") as f:
        meta = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
    assert meta["workbench.session"]["format"] == "workbench-session/2"
    assert json.loads(meta["workbench.session"]["session"]) == {"kind": "test", "rate_hz": 1e4}
    assert os.path.getsize(tmp_path / "a.mcap") > 0


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="sync_file_range is Linux's")
def test_early_writeback_starts_the_disk_on_linux(tmp_path):
    from workbench.logs.output import WRITEBACK_BYTES, EarlyWriteback, _sync_file_range

    call = _sync_file_range()
    with open(tmp_path / "f", "wb") as f:
        f.write(b"\0" * WRITEBACK_BYTES)
        f.flush()
        assert call(f.fileno(), 0, WRITEBACK_BYTES, 2) == 0  # SYNC_FILE_RANGE_WRITE accepted
        early = EarlyWriteback(f)
        early.handed(WRITEBACK_BYTES - 1)
        assert early._done == 0  # below the threshold nothing is started
        early.handed(WRITEBACK_BYTES)
        assert early._done == WRITEBACK_BYTES
