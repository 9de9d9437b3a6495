"""Dataset versions: built once, immutable, verifiable, and refusing bad data by name."""

import json
import multiprocessing
import os

import numpy as np
import polars as pl
import pytest
from conftest import run_main as run_cli  # in this process: no command here needs its own

from workbench.datasets import BuildConfig, DatasetVersion, Store, create, load_toml
from workbench.errors import ConfigError, LogFormatError
from workbench.logs import SessionWriter
from workbench.signals import COMMAND, DISPLACEMENT, T_NS, TRUE_DISPLACEMENT
from workbench.workspace import Workspace

CHANNELS = (T_NS, COMMAND, DISPLACEMENT, TRUE_DISPLACEMENT)


def make_log(path, n=5000, rate=1000.0, seed=0, channels=CHANNELS, edit=None, finish=True):
    rng = np.random.default_rng(seed)
    t = np.arange(1, n + 1, dtype=np.int64) * round(1e9 / rate)
    u = np.sin(np.arange(n) * 0.01) + 0.1 * rng.normal(size=n)
    data = {"t_ns": t, "command": u, "displacement": 0.5 * u + 0.01 * rng.normal(size=n),
            "true_displacement": 0.5 * u}
    data = {c.name: data[c.name] for c in channels}
    if edit:
        edit(data)
    w = SessionWriter(path, session={"kind": "test", "rate_hz": rate}, force=True,
                      streams={"/samples": channels})
    for s in range(0, n, 500):
        w.write("/samples", {k: v[s:s + 500] for k, v in data.items()})
    if finish:
        w.close()
    else:
        w.flush()  # the process "dies" here: no footer, and the log keeps its partial name
        w.written.replace(path)  # as if copied off the crashed machine
    return path


@pytest.fixture
def ws(tmp_path):
    (tmp_path / "runs").mkdir()
    return Workspace.resolve(tmp_path)


def build(ws, *sources, name="d", **kw):
    return create(BuildConfig(name=name, sources=tuple(str(s) for s in sources), **kw), ws)


def test_version_layout_manifest_and_contiguous_splits(ws):
    log = make_log(ws.runs / "a.mcap")
    r = build(ws, "runs/a.mcap")
    assert r.created and r.ref.id == "d@v1"
    m = r.manifest
    assert m["format"] == "workbench-dataset/1" and m["rate_hz"] == pytest.approx(1000.0)
    assert m["sources"][0]["path"] == "runs/a.mcap" and m["sources"][0]["session"]["kind"] == "test"
    assert [c["name"] for c in m["columns"]] == ["t_ns", "command", "displacement",
                                                 "true_displacement"]
    assert {s: v["rows"] for s, v in m["splits"].items()} == {"train": 3500, "val": 750, "test": 750}
    ds = DatasetVersion.open("d", ws)
    parts = {s: next(ds.split(s).segments()) for s in ("train", "val", "test")}
    assert parts["train"]["t_ns"][-1] < parts["val"]["t_ns"][0] < parts["test"]["t_ns"][0]
    everything = pl.read_parquet(log.parent.parent / "datasets/d/v1/data/**/*.parquet",
                                 hive_partitioning=True)
    assert set(everything["split"].unique()) == {"train", "val", "test"}
    train = parts["train"]["displacement"]
    st = ds.statistics["displacement"]
    assert st["mean"] == pytest.approx(train.mean()) and st["std"] == pytest.approx(train.std())


def test_identical_inputs_keep_the_version_changed_inputs_make_the_next(ws):
    make_log(ws.runs / "a.mcap")
    assert build(ws, "runs/a.mcap").ref.id == "d@v1"
    again = build(ws, "runs/a.mcap")
    assert again.ref.id == "d@v1" and not again.created
    assert build(ws, "runs/a.mcap", split=(0.8, 0.1, 0.1)).ref.id == "d@v2"
    make_log(ws.runs / "a.mcap", seed=1)  # same path, new bytes
    assert build(ws, "runs/a.mcap").ref.id == "d@v3"
    assert Store(ws).versions("d") == [1, 2, 3]


def test_verify_catches_a_changed_byte_and_a_changed_source(ws):
    make_log(ws.runs / "a.mcap")
    ref = build(ws, "runs/a.mcap").ref
    store = Store(ws)
    assert store.verify(ref) == ([], [])
    part = next((ref.path / "data").rglob("*.parquet"))
    part.write_bytes(part.read_bytes() + b"x")
    problems, _ = store.verify(ref)
    assert any("changed (SHA-256 mismatch)" in p for p in problems)
    make_log(ws.runs / "a.mcap", seed=5)
    assert any("source runs/a.mcap changed" in p for p in store.verify(ref)[0])
    os.remove(ws.runs / "a.mcap")
    assert any("gone" in n for n in store.verify(ref)[1])


def test_segments_split_by_log_resample_and_toml(ws):
    for i in range(3):
        make_log(ws.runs / f"{i}.mcap", seed=i)
    r = build(ws, "runs/0.mcap", "runs/1.mcap", "runs/2.mcap", split_by="log",
              split=(0.34, 0.33, 0.33))
    assert [s["split"] for s in r.manifest["segments"]] == ["train", "val", "test"]
    r = build(ws, "runs/0.mcap", name="cut", segments=((1.0, 2.0), (3.0, None)),
              split=(1.0, 0.0, 0.0))
    rows = [s["rows"] for s in r.manifest["segments"]]
    assert rows == [1000, 2000]
    make_log(ws.runs / "fast.mcap", rate=2000.0, n=10000)
    with pytest.raises(LogFormatError, match="mixed sample rates.*pass --resample"):
        build(ws, "runs/0.mcap", "runs/fast.mcap", name="mix")
    r = build(ws, "runs/0.mcap", "runs/fast.mcap", name="mix", resample_hz=1000.0)
    assert r.manifest["rate_hz"] == pytest.approx(1000.0)
    assert sum(s["rows"] for s in r.manifest["splits"].values()) == 10000
    spec = ws.root / "spec.toml"
    spec.write_text('name = "fromtoml"\nsources = ["runs/0.mcap"]\nsplit = [0.5, 0.5, 0.0]\n')
    r = create(load_toml(spec), ws)
    assert r.ref.id == "fromtoml@v1" and r.manifest["splits"]["test"]["rows"] == 0
    spec.write_text('name = "x"\nsource = ["runs/0.mcap"]\n')
    with pytest.raises(ConfigError, match="unknown key.*source"):
        load_toml(spec)


def _set(column, index, value):
    def edit(d):
        d[column] = d[column].copy()
        d[column][index] = value
    return edit


BAD = [
    ("missing", {"channels": (T_NS, COMMAND)}, "no channel 'displacement'"),
    ("back", {"edit": _set("t_ns", 300, 1)}, "timestamp goes backwards at row 300"),
    ("dup", {"edit": lambda d: d["t_ns"].__setitem__(301, d["t_ns"][300])},
     "timestamp is repeated at row 301"),
    ("nan", {"edit": _set("displacement", 1234, np.nan)}, "'displacement' is nan at row 1234"),
    ("inf", {"edit": _set("command", 7, np.inf)}, "'command' is inf at row 7"),
    ("gap", {"edit": lambda d: d["t_ns"].__setitem__(slice(2000, None), d["t_ns"][2000:] + 10**7)},
     "gap of 11.000 ms before row 2000"),
    ("jitter", {"edit": lambda d: d["t_ns"].__setitem__(slice(1, None, 2), d["t_ns"][1::2] + 10**5)},
     r"irregular sampling at row \d.*--resample"),
    ("truncated", {"finish": False}, "truncated log.*--allow-truncated"),
]


@pytest.mark.parametrize("name,kw,message", BAD, ids=[b[0] for b in BAD])
def test_bad_logs_are_refused_naming_file_channel_and_row(ws, name, kw, message):
    path = make_log(ws.runs / f"{name}.mcap", **kw)
    with pytest.raises((LogFormatError, ConfigError), match=message) as info:
        build(ws, f"runs/{name}.mcap", name=name)
    assert f"{name}.mcap" in str(info.value)
    assert not ws.datasets.exists()  # a refused build leaves no folder, empty or not
    del path


def test_truncated_log_can_be_used_on_request(ws):
    make_log(ws.runs / "t.mcap", finish=False)
    with pytest.warns(UserWarning):
        r = build(ws, "runs/t.mcap", allow_truncated=True)
    assert r.manifest["sources"][0]["complete"] is False


def test_empty_log_units_and_missing_versions(ws):
    w = SessionWriter(ws.runs / "empty.mcap", session={}, streams={"/samples": CHANNELS})
    w.close()
    with pytest.raises(LogFormatError, match="empty.mcap: empty log"):
        build(ws, "runs/empty.mcap")
    make_log(ws.runs / "a.mcap")
    make_log(ws.runs / "b.mcap", channels=(T_NS, COMMAND, DISPLACEMENT.__class__(
        **{**DISPLACEMENT.__dict__, "unit": "mm"})))
    with pytest.raises(LogFormatError, match="'displacement' is in 'mm', earlier sources in 'um'"):
        build(ws, "runs/a.mcap", "runs/b.mcap", name="units")
    build(ws, "runs/a.mcap")
    with pytest.raises(ConfigError, match="has no version v9; it has v1"):
        Store(ws).resolve("d@v9")
    with pytest.raises(ConfigError, match="no dataset 'zz'"):
        Store(ws).resolve("zz")
    with pytest.raises(ConfigError, match="no such session log"):
        build(ws, "runs/none.mcap")
    with pytest.raises(ConfigError, match="dataset name"):
        BuildConfig(name="a@b", sources=("x",))


def test_a_crash_mid_build_leaves_no_version(ws):
    make_log(ws.runs / "a.mcap")
    make_log(ws.runs / "b.mcap", seed=1)

    def die(i, n, path):
        if i == 1:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        create(BuildConfig(name="d", sources=("runs/a.mcap", "runs/b.mcap")), ws, on_source=die)
    assert Store(ws).versions("d") == [] and not ws.datasets.exists()
    build(ws, "runs/a.mcap", name="other")  # datasets/ exists now: a failure keeps it, and
    with pytest.raises(KeyboardInterrupt):  # leaves neither d/ nor a staging folder in it
        create(BuildConfig(name="d", sources=("runs/a.mcap", "runs/b.mcap")), ws, on_source=die)
    assert sorted(p.name for p in ws.datasets.iterdir()) == ["other"]


def _concurrent(args):
    root, seed_split = args
    ws = Workspace.resolve(root)
    r = create(BuildConfig(name="c", sources=("runs/a.mcap",), split=seed_split), ws)
    return r.ref.id


def test_concurrent_creates_do_not_corrupt(ws):
    make_log(ws.runs / "a.mcap", n=50_000)
    ctx = multiprocessing.get_context("spawn")
    with ctx.Pool(4) as pool:
        same = pool.map(_concurrent, [(str(ws.root), (0.7, 0.15, 0.15))] * 4)
        different = pool.map(_concurrent, [(str(ws.root), (0.5 + i / 10, 0.5 - i / 10, 0.0))
                                           for i in range(4)])
    assert set(same) == {"c@v1"}
    assert sorted(different) == ["c@v2", "c@v3", "c@v4", "c@v5"]
    store = Store(ws)
    for v in store.versions("c"):
        assert store.verify(store.resolve(f"c@v{v}"))[0] == []
    assert not list((ws.datasets / "c").glob(".tmp-*"))


def test_cli_create_show_list_verify(ws):
    make_log(ws.runs / "a.mcap")
    out = run_cli("datasets", "create", "p", "--from", "runs/a.mcap", "--workspace", ws.root)
    assert "p@v1" in out.stdout
    again = run_cli("datasets", "create", "p", "--from", "runs/a.mcap", "--workspace", ws.root)
    assert "p@v1" in again.stdout and "unchanged" in again.stdout
    assert "train" in run_cli("datasets", "show", "p@v1", "--workspace", ws.root).stdout
    assert "p@v1" in run_cli("datasets", "list", "--workspace", ws.root).stdout
    shown = json.loads(run_cli("datasets", "show", "p", "--json", "--workspace", ws.root).stdout)
    assert shown["id"] == "p@v1"
    assert run_cli("datasets", "verify", "p", "--workspace", ws.root).returncode == 0
    bad = run_cli("datasets", "show", "p@v4", "--workspace", ws.root, check=False)
    assert bad.returncode == 2 and "has no version v4" in bad.stderr


def test_verify_covers_the_manifest_and_every_version_of_a_name(ws):
    make_log(ws.runs / "a.mcap")
    v1 = build(ws, "runs/a.mcap").ref
    v2 = build(ws, "runs/a.mcap", split=(0.8, 0.1, 0.1)).ref
    store = Store(ws)
    assert (v1.path / "manifest.json.sha256").read_text().endswith("  manifest.json\n")
    manifest = v1.path / "manifest.json"
    doc = json.loads(manifest.read_text())
    doc["splits"]["train"]["rows"] += 1  # an edited row count
    manifest.write_text(json.dumps(doc))
    problems, _ = store.verify(v1)
    assert any("manifest.json changed since the build" in p for p in problems)
    assert any("split 'train' does not tally" in p for p in problems)
    assert store.verify(v2) == ([], [])
    out = run_cli("datasets", "verify", "d", "--workspace", ws.root, check=False)
    assert out.returncode == 1 and "d@v1: manifest.json changed" in out.stdout
    assert "d@v2: OK" in out.stdout  # a bare name checks every version, not only the latest
    with pytest.raises(LogFormatError, match="manifest.json: changed since the build"):
        DatasetVersion.open("d@v1", ws)
    # an edit the tallies cannot see, with the sidecar gone: the Parquet row count can
    doc = json.loads(manifest.read_text())
    doc["splits"]["train"]["rows"] -= 1
    doc["segments"][0]["rows"] += 5
    doc["splits"][doc["segments"][0]["split"]]["rows"] += 5
    manifest.write_text(json.dumps(doc))
    (v1.path / "manifest.json.sha256").unlink()
    problems, notes = store.verify(v1)
    assert any("holds 3500 rows, the manifest says 3505" in p for p in problems)
    assert any("no manifest.json.sha256" in n for n in notes)


def test_reading_a_split_checks_every_file_it_reads(ws):
    make_log(ws.runs / "a.mcap")
    ref = build(ws, "runs/a.mcap").ref
    part = next((ref.path / "data" / "split=val").rglob("*.parquet"))
    part.write_bytes(part.read_bytes() + b"x")
    ds = DatasetVersion.open("d", ws)
    assert next(ds.split("train").segments())["command"].size == 3500  # untouched: read
    with pytest.raises(LogFormatError, match="split=val.*changed since the build"):
        next(ds.split("val").segments())
    part.unlink()
    with pytest.raises(LogFormatError, match="missing data file"):
        next(ds.split("val").segments())
    # a version built before CRCs were recorded is checked with the SHA-256 instead
    manifest = ref.path / "manifest.json"
    doc = json.loads(manifest.read_text())
    for seg in doc["segments"]:
        assert 0 <= seg.pop("crc32") < 2**32
    manifest.write_text(json.dumps(doc))
    (ref.path / "manifest.json.sha256").unlink()
    train = next((ref.path / "data" / "split=train").rglob("*.parquet"))
    train.write_bytes(train.read_bytes()[:-1] + bytes([train.read_bytes()[-1] ^ 1]))
    with pytest.raises(LogFormatError, match="split=train.*SHA-256 mismatch"):
        next(DatasetVersion.open("d", ws).split("train").segments())


def test_a_manifest_naming_files_outside_its_version_is_refused(ws):
    make_log(ws.runs / "a.mcap")
    ref = build(ws, "runs/a.mcap").ref
    (ref.path / "manifest.json.sha256").unlink()  # a crafted version comes without one
    manifest = ref.path / "manifest.json"
    original = manifest.read_text()
    doc = json.loads(original)
    doc["segments"][0]["file"] = "../../../../etc/passwd"
    manifest.write_text(json.dumps(doc))
    with pytest.raises(LogFormatError, match="names the data file '../../../../etc/passwd'"):
        DatasetVersion.open("d", ws)
    for edit, message in ((lambda d: d.pop("segments"), "'segments' is NoneType"),
                          (lambda d: d.update(rate_hz="fast"), "rate_hz 'fast'"),
                          (lambda d: d.update(splits=[]), "'splits' is list")):
        doc = json.loads(original)
        edit(doc)
        manifest.write_text(json.dumps(doc))
        with pytest.raises(LogFormatError, match=message):
            Store(ws).manifest(Store(ws).resolve("d"))


def test_the_same_source_twice_is_refused_by_path_or_by_content(ws):
    make_log(ws.runs / "a.mcap")
    (ws.runs / "copy.mcap").write_bytes((ws.runs / "a.mcap").read_bytes())
    with pytest.raises(ConfigError, match="source runs/a.mcap is given twice"):
        build(ws, "runs/a.mcap", "runs/a.mcap")
    with pytest.raises(ConfigError, match="runs/copy.mcap has the same bytes as runs/a.mcap"):
        build(ws, "runs/a.mcap", "runs/copy.mcap")
    assert not ws.datasets.exists()


def test_values_whose_square_overflows_are_refused_at_the_build_by_row(ws):
    make_log(ws.runs / "big.mcap", edit=_set("displacement", 4321, 1e305))
    with pytest.raises(LogFormatError, match="'displacement' is 1e\\+305 at row 4321, beyond"):
        build(ws, "runs/big.mcap")
