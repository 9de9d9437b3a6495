"""The session-log reader on untrusted bytes (hypothesis): random files, random records, flipped
bytes, and a log cut at every chunk boundary and inside every chunk. Whatever it is given, it
returns a log or raises one LogFormatError; a cut log gives back exactly its complete chunks and
never reads as completed. The expected chunks come from mcap's and protobuf's own readers, not
from the workbench's."""

import struct
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory
from mcap_truth import chunks_of

from workbench.errors import LogFormatError
from workbench.logs import SessionWriter, read_log
from workbench.logs.container import MAGIC
from workbench.signals import COMMAND, DISPLACEMENT, T_NS, TRUE_DISPLACEMENT

FUZZ = settings(max_examples=100, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture,
                                       HealthCheck.too_slow])
CHANNELS = (T_NS, COMMAND, DISPLACEMENT, TRUE_DISPLACEMENT)


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    """A finished log of 24 blocks of 1000 samples (12 chunks), its bytes, per chunk its end
    offset and /samples count as mcap and protobuf see them, and every t_ns."""
    path = tmp_path_factory.mktemp("fuzz") / "a.mcap"
    rng = np.random.default_rng(7)
    with SessionWriter(path, session={"kind": "test", "period_ns": 100_000,
                                      "phases_ns": {"run": [100_000, 24_000 * 100_000]}},
                       streams={"/samples": CHANNELS}) as w:
        for b in range(24):
            t = (b * 1000 + 1 + np.arange(1000, dtype=np.int64)) * 100_000
            w.write("/samples", {"t_ns": t, **{c.name: rng.normal(size=1000)
                                               for c in CHANNELS[1:]}})
    data = path.read_bytes()
    t = np.concatenate([_t(m) for m in _all_samples(path)])
    return data, chunks_of(data), t, tmp_path_factory.mktemp("cuts")


def _all_samples(path):
    with open(path, "rb") as f:
        return [m for _, _, _, m in make_reader(f, decoder_factories=[DecoderFactory()])
                .iter_decoded_messages(topics=["/samples"])]


def _t(message):
    return np.array(message.t_ns, dtype=np.int64)


def _read_quietly(path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return read_log(path)


def _check_cut(log, cut: int) -> None:
    data, chunks, t, folder = log
    path = folder / f"cut{cut}.mcap"
    path.write_bytes(data[:cut])
    expected = sum(n for end, n in chunks if end <= cut)
    try:
        got = _read_quietly(path)
    except LogFormatError:
        assert cut < len(MAGIC), f"a cut at byte {cut} was refused"
        return
    assert got.status == "truncated" and got.complete is False, f"cut at {cut}"
    if "/samples" not in got.topics:  # cut before its channel record: nothing to keep
        assert expected == 0
        return
    frame = got.frame()
    assert frame.height == expected, f"cut at {cut}: {frame.height} samples, {expected} expected"
    assert np.array_equal(frame["t_ns"].to_numpy(), t[:expected])
    assert got.loss["samples_missing"] == 24_000 - expected  # the session record comes first


def test_a_cut_at_every_chunk_boundary_keeps_every_chunk_before_it(log):
    data, chunks, _, _ = log
    assert len(chunks) >= 10 and sum(n for _, n in chunks) == 24_000
    for end, _ in chunks:
        for cut in (end - 1, end, end + 1):
            _check_cut(log, cut)
    for cut in (len(data) - 1, len(data) - 8, len(data) - 9, 0, 5, 8, 9):  # the footer, the start
        _check_cut(log, cut)


@FUZZ
@given(st.data())
def test_a_cut_inside_any_chunk_keeps_every_chunk_before_it(log, data):
    whole, chunks, _, _ = log
    k = data.draw(st.integers(0, len(chunks) - 1))
    start = chunks[k - 1][0] if k else 0
    _check_cut(log, data.draw(st.integers(start, chunks[k][0])))


@FUZZ
@given(st.integers(min_value=0))
def test_a_cut_at_any_byte_never_reads_completed(log, cut):
    _check_cut(log, cut % len(log[0]))


def _refused_or_read(path):
    try:
        got = _read_quietly(path)
    except LogFormatError as exc:
        assert str(path) in str(exc)
        return None
    if not got.complete:
        assert got.status == "truncated"
    for name in got.topics:
        got.frame(name)
    return got


@FUZZ
@given(st.binary(max_size=2000), st.booleans())
def test_random_bytes_are_refused_in_one_line_or_read(tmp_path, blob, magic):
    path = tmp_path / "random.mcap"
    path.write_bytes((MAGIC if magic else b"") + blob)
    _refused_or_read(path)


_OPCODES = [int(o) for o in Opcode]


@FUZZ
@given(st.lists(st.tuples(st.sampled_from(_OPCODES), st.binary(max_size=120)), max_size=12))
def test_random_records_are_refused_in_one_line_or_read(tmp_path, records):
    blob = MAGIC + b"".join(struct.pack("<BQ", op, len(body)) + body for op, body in records)
    path = tmp_path / "records.mcap"
    path.write_bytes(blob)
    _refused_or_read(path)


@FUZZ
@given(st.lists(st.tuples(st.integers(min_value=0), st.integers(0, 255)), min_size=1,
                max_size=4))
def test_a_log_with_flipped_bytes_is_refused_in_one_line_or_read(log, flips):
    data, _, _, folder = log
    blob = bytearray(data)
    for at, value in flips:
        blob[at % len(blob)] = value
    path = folder / "flipped.mcap"
    path.write_bytes(bytes(blob))
    _refused_or_read(path)
