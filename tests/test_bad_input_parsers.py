"""Property-based tests of the parsers that read untrusted bytes: the GCS reply parser (a device
or anything posing as one on a serial port), the rig spec, and the pipeline recipe loader.

Whatever arrives, a parser returns a well-formed value or raises the workbench's own error
for that input (`GarbledAnswer`/`LinkTimeout`/`GcsError` for a device, `ConfigError` for a spec
or a recipe) — never another exception, which the command line would have to call a bug.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from workbench.errors import ConfigError, RigError
from workbench.rigs.gcs import GcsClient, GcsSpec, parse_record, parse_spec

FAST = settings(max_examples=300, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.too_slow])


class FakePort:
    """A serial port that answers with ``data`` whatever is sent, then times out."""

    def __init__(self, data: bytes):
        self.data = data

    def write(self, raw: bytes) -> int:
        return len(raw)

    def read_until(self, terminator: bytes = b"\n") -> bytes:
        cut = self.data.find(terminator)
        end = len(self.data) if cut < 0 else cut + 1
        out, self.data = self.data[:end], self.data[end:]
        return out

    def reset_input_buffer(self) -> None:
        pass

    def close(self) -> None:
        pass


def client(data: bytes) -> GcsClient:
    c = GcsClient.__new__(GcsClient)  # no port opened: the fake stands in for the device
    c.port_name, c.baud, c.timeout_s, c.check_errors = "fake", 115200, 0.1, True
    c.port = FakePort(data)
    return c


NUMBERS = st.one_of(st.floats(allow_nan=True, allow_infinity=True).map(repr),
                    st.integers(-10**30, 10**30).map(str),
                    st.sampled_from(["", " ", "nan", "-inf", "1e999", "0x10", "1_0", "١٢", "²"]))
KEY_VALUE = st.tuples(st.sampled_from(["1", "2", "A", " 1", "1 0x0E000200", ""]),
                      st.sampled_from(["=", " = ", ""]), NUMBERS).map("".join)
HEADER = st.tuples(st.sampled_from(["# ", "#", ""]),
                   st.sampled_from(["DIM", "SAMPLE_TIME", "NDATA", "END_HEADER", "X"]),
                   st.sampled_from([" = ", "=", ""]), NUMBERS).map("".join)
LINE = st.one_of(KEY_VALUE, HEADER, st.lists(NUMBERS, max_size=6).map(" ".join),
                 st.text(max_size=30))
ANSWER = st.one_of(
    st.lists(st.tuples(LINE, st.sampled_from(["\n", " \n", ""])), max_size=12).map(
        lambda lines: "".join(a + b for a, b in lines).encode("utf-8", "surrogatepass")),
    st.binary(max_size=200))


@FAST
@given(ANSWER)
@example(b"# DIM = 0\n# END_HEADER\n1 2\n")
@example(b"# DIM = x\n# END_HEADER \n")
@example(b"# SAMPLE_TIME = nan \n# DIM = 2 \n# END_HEADER \n1 2\n")
@example(b"1=nan\n")
@example(b"0x0E000200=0\n")
def test_no_device_answer_raises_anything_but_a_rig_error(data):
    for call in (lambda c: c.query("X"), lambda c: c.values("POS?"), lambda c: c.error(),
                 lambda c: c.raise_error("SVA 1 0"), lambda c: c.servo_time_s(),
                 lambda c: c.read_record([1, 2], 7), lambda c: c.identify()):
        try:
            result = call(client(data))
        except RigError:
            continue
        if isinstance(result, float):
            assert math.isfinite(result)
        elif isinstance(result, tuple):  # read_record: (sample time, rows)
            sample_time, rows = result
            assert sample_time > 0 and math.isfinite(sample_time)
            assert rows.ndim == 2 and rows.shape[1] == 2 and np.all(np.isfinite(rows))


@FAST
@given(st.lists(LINE, max_size=12))
@example(["# DIM = 0", "# END_HEADER", "1"])
@example(["# DIM = -1", "# END_HEADER", "1"])
@example(["# DIM = ²", "# END_HEADER", "1"])
def test_a_data_recorder_answer_is_a_finite_table_or_garbled(lines):
    try:
        header, rows = parse_record(lines)
    except RigError:
        return
    assert isinstance(header, dict) and rows.ndim == 2 and 1 <= rows.shape[1] <= 64
    assert np.all(np.isfinite(rows))


@FAST
@given(st.text(max_size=60))
@example("/dev/ttyUSB0?baud=abc")
@example("/dev/x?baud=1e9&rate=nan")
@example("/dev/x?axis=")
@example("?baud=9600")
def test_a_rig_spec_is_checked_before_any_port_opens(text):
    try:
        spec = parse_spec("gcs:" + text)
    except ConfigError:
        return
    assert isinstance(spec, GcsSpec) and spec.port and 50 <= spec.baud <= 10_000_000
    assert spec.axis.isascii() and spec.axis.replace("_", "").isalnum()
    assert 0 < spec.timeout_s <= 60 and (spec.rate_hz is None or math.isfinite(spec.rate_hz))


# -- the recipe loader (workbench/pipeline/recipe.py, the lead's; tested here, not changed) -----

def _toml(value) -> str:
    """A TOML inline value for the JSON-like ``value`` (the loader is fed valid TOML)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value) if math.isfinite(value) else ("nan" if value != value else
                                                         ("inf" if value > 0 else "-inf"))
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, list):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    return "{" + ", ".join(f'"{k}" = {_toml(v)}' for k, v in value.items()) + "}"


SCALARS = st.one_of(st.booleans(), st.integers(-5, 5), st.floats(allow_nan=False),
                    st.sampled_from(["acquire", "plants list", "runs/a.mcap", "${x}", "${workspace}",
                                     "", "1", "true"]))
VALUES = st.recursive(SCALARS, lambda inner: st.one_of(
    st.lists(inner, max_size=3), st.dictionaries(st.sampled_from(
        ["verb", "args", "name", "note", "out", "duration", "background", "ready", "accept-exit",
         "x", "seed"]), inner, max_size=4)), max_leaves=12)
DOCS = st.dictionaries(st.sampled_from(["pipeline", "vars", "stage", "other"]), VALUES,
                       max_size=3).map(lambda d: "".join(f"{k} = {_toml(v)}\n" for k, v in d.items()))


@pytest.fixture(scope="module")
def recipe_verbs():
    from workbench.cli import build_parser
    from workbench.cli.verbs import verbs

    return verbs(build_parser())


def _load(tmp_path: Path, raw: bytes, verbs):
    from workbench.pipeline.recipe import load

    path = tmp_path / "r.toml"
    path.write_bytes(raw)
    try:
        load(path, verbs, {}, builtins={"workspace": str(tmp_path)})
    except ConfigError:
        pass


RECIPE_BUGS = [  # the loader once let TypeError/AttributeError/UnicodeDecodeError out
    ("pipeline-not-a-table", b'pipeline = "x"\n[stage.a]\nverb = "acquire"\n'),
    ("vars-not-a-table", b'vars = 1\n[stage.a]\nverb = "acquire"\n'),
    ("stage-not-a-table", b"stage = 1\n"),
    ("args-a-number", b'[stage.a]\nverb = "acquire"\nargs = 5\n'),
    ("verb-a-list", b'[stage.a]\nverb = ["acquire"]\n'),
    ("not-utf8", b"\xff\xfe[stage]\n"),
]


@settings(max_examples=200, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(st.one_of(DOCS.map(str.encode), st.binary(max_size=80)))
def test_any_recipe_document_loads_or_is_refused_as_a_recipe_error(tmp_path, recipe_verbs, raw):
    _load(tmp_path, raw, recipe_verbs)


@pytest.mark.parametrize("raw", [pytest.param(r, id=n) for n, r in RECIPE_BUGS])
def test_recipe_documents_that_once_broke_the_loader_are_refused(tmp_path, recipe_verbs, raw):
    from workbench.pipeline.recipe import load

    (tmp_path / "r.toml").write_bytes(raw)
    with pytest.raises(ConfigError, match="r.toml"):
        load(tmp_path / "r.toml", recipe_verbs, {}, builtins={"workspace": str(tmp_path)})


@settings(max_examples=150, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(st.dictionaries(st.sampled_from(["duration", "seed", "out", "settle", "plant-arg"]),
                       SCALARS, max_size=3))
def test_recipes_with_table_shaped_stages_load_or_are_refused(tmp_path, recipe_verbs, options):
    """The well-formed shape the loader does handle: every option of one acquire stage."""
    body = "".join(f'{k} = {_toml(v)}\n' for k, v in options.items())
    _load(tmp_path, f'[pipeline]\nname = "p"\n[stage.a]\nverb = "acquire"\n{body}'.encode(),
          recipe_verbs)
