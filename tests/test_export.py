"""Export: the generated C reproduces the Python runtime (bit for bit in double where the
Python runs numba), refuses what it cannot export, runs in a trial as `--backend c`, and the
ONNX / .npz / .mat exports reproduce their models."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from workbench.control.base import Limits
from workbench.control.dlmpc import DlmpcConfig, DlmpcController
from workbench.control.nmpc import NmpcConfig, NmpcController
from workbench.control.pid import PidConfig, PidController
from workbench.export import verify as V
from workbench.export.binding import build
from workbench.export.cgen import controller_sources, model_sources
from workbench.export.folder import write_files
from workbench.models.features import Scales
from workbench.models.narmax import NarmaxConfig, NarmaxModel, initial_theta

CC = shutil.which("cc") or shutil.which("gcc")
pytestmark = pytest.mark.skipif(CC is None, reason="needs a C compiler")
LIMITS = Limits(-20.0, 120.0, 2.0)


def random_model(form="hysteretic", creep=(0.1, 1.0, 10.0), hidden=5, seed=3):
    """A NARMAX model with random weights and creep gains, at p753-like scales."""
    config = NarmaxConfig(form=form, na=3 if form != "paper" else 2, nb=2, hidden=hidden,
                          creep_taus_s=creep)
    theta = initial_theta(config, seed=seed)
    rng = np.random.default_rng(seed + 1)
    if creep:
        theta[-len(creep):] = rng.uniform(0.005, 0.03, len(creep))
    w2 = config.hidden * config.lags().width + config.hidden
    theta[w2:w2 + hidden] = rng.normal(0, 0.5, hidden)
    return NarmaxModel(config, Scales(48.0, 15.0, 6.3, 1.75, 1.03, 0.098), 10_000.0, theta)


def record(steps=1200, seed=0, preview=7):
    """Recorded inputs: a 50 Hz sine reference and a measurement that lags it, with noise."""
    rng = np.random.default_rng(seed)
    k = np.arange(steps + preview)
    ref = 6.0 + 3.0 * np.sin(2 * np.pi * 50 * k / 1e4)
    y = np.r_[6.0, ref[:steps - 1]] + rng.normal(0, 0.01, steps)
    return V.Record(ref, y, np.zeros(steps + 1), (6.0, 40.0), {"kind": "test"})


def compiled(gen, tmp_path):
    write_files(tmp_path, gen.files)
    return build(gen, tmp_path)


@pytest.mark.parametrize("form,state", [("hysteretic", "filtered"), ("paper", "model"),
                                        ("increment", "measured")])
def test_c_nmpc_is_the_numba_nmpc_bit_for_bit(tmp_path, form, state):
    """Every regressor form and predictor state, with a slew limit that clamps (the filtered
    and model states then predict the applied command again)."""
    ctl = NmpcController(random_model(form), LIMITS,
                         NmpcConfig(state=state, noise_um=0.0005, disturbance_pole=0.5))
    binding = compiled(controller_sources(ctl), tmp_path)
    rec = record()
    python = V.python_commands(ctl, rec)
    c, _ = V.c_commands(binding, rec)
    assert np.any(np.abs(np.diff(python)) >= LIMITS.slew_per_step - 1e-12)  # clamped somewhere
    assert np.array_equal(c, python)


def test_c_pid_is_the_python_pid_bit_for_bit_through_saturation(tmp_path):
    ctl = PidController(PidConfig(kp=2.0, ki=3e4, kd=1e-4), Limits(0.0, 60.0, 5.0), 1e4)
    binding = compiled(controller_sources(ctl), tmp_path)
    rec = record(2000, preview=1)
    rec.reference[800:1200] += 40.0  # beyond what the range allows: saturation, anti-windup
    python = V.python_commands(ctl, rec)
    c, _ = V.c_commands(binding, rec)
    assert np.any(python == 60.0) and np.array_equal(c, python)


def test_c_dlmpc_follows_the_python_dlmpc_within_its_bound(tmp_path):
    ctl = DlmpcController(random_model(), LIMITS, DlmpcConfig())
    binding = compiled(controller_sources(ctl), tmp_path)
    rec = record(300)
    result = V.agreement(V.python_commands(ctl, rec), V.c_commands(binding, rec)[0],
                         V.BOUNDS["double"]["dlmpc"])
    assert result["passed"], result


@pytest.mark.parametrize("form,creep", [("hysteretic", (0.1, 1.0, 10.0)), ("paper", ())])
def test_c_free_run_is_narmax_simulate_bit_for_bit(tmp_path, form, creep):
    model = random_model(form, creep)
    binding = compiled(model_sources(model), tmp_path)
    u = 48 + 15 * np.sin(np.linspace(0, 20, 3000)) + np.random.default_rng(1).normal(0, 1, 3000)
    y = np.full(u.size, 6.0) + np.arange(u.size) * 1e-4
    python = model.simulate(u, y_init=y)
    c = V.c_free_run(binding, u, y[:model.config.na])
    assert np.array_equal(c, python)


def test_the_generated_c_is_strict_c99_without_a_warning(tmp_path):
    for ctl in (NmpcController(random_model("paper", ()), LIMITS, NmpcConfig()),
                PidController(PidConfig(kp=1.0, ki=1.0), Limits(0, 1), 100.0)):
        gen = controller_sources(ctl, precision="float")
        write_files(tmp_path, gen.files)
        for name in gen.sources:
            proc = subprocess.run([CC, "-std=c99", "-pedantic", "-Wall", "-Wextra", "-Werror",
                                   "-fsyntax-only", "-I", str(tmp_path), str(tmp_path / name)],
                                  capture_output=True, text=True)
            assert proc.returncode == 0, proc.stderr


def test_a_controller_without_a_c_form_is_refused():
    from workbench.errors import ConfigError
    from workbench.export.backend import c_controller

    class Other:
        name = "iftsmc"

    with pytest.raises(ConfigError, match="no C form; C export covers nmpc, dlmpc, pid"):
        c_controller(Other())


def test_a_failed_verification_writes_nothing(tmp_path, monkeypatch):
    from workbench.export.run import ExportConfig, run_export

    monkeypatch.setitem(V.BOUNDS["float"], "pid", 1e-15)  # a bound float cannot meet
    out = tmp_path / "pid"
    cfg = ExportConfig(target="c", out=out, controller="pid", precision="float", steps=500,
                       options={"kp": 1.0, "ki": 1e4})
    with pytest.raises(V.VerificationFailed, match="nothing was written"):
        run_export(cfg)
    assert not out.exists() and list(tmp_path.iterdir()) == []


# --- end to end: a fitted model, the command line, the examples -----------------------------

@pytest.fixture(scope="module")
def ws(tmp_path_factory):
    """A workspace with a quickly fitted p753 NARMAX (seconds, 5 neurons) and a GRU with
    random weights."""
    sys.path.insert(0, str(Path(__file__).parent.parent / "benchmarks"))
    from bench_identification import _records

    from workbench.models.artifacts import save
    from workbench.models.gru import GruConfig, GruScales
    from workbench.training.torch_models import TorchGru, gru_from_torch
    from workbench.training.narmax_fit import NarmaxFitConfig, fit_narmax

    root = tmp_path_factory.mktemp("export")
    train, val = _records(8000, 1), _records(3000, 2)
    model, _ = fit_narmax(NarmaxConfig(hidden=5), NarmaxFitConfig(windows=(), max_iter=15),
                          train, val)
    u, y = train.inputs[0], train.outputs[0]
    dataset = {"id": "test@v1", "ranges": {"command": [float(u.min()), float(u.max())],
                                           "displacement": [float(y.min()), float(y.max())]}}
    save(model, root / "models" / "n", dataset=dataset, report={})
    import torch

    torch.manual_seed(0)
    gru = gru_from_torch(GruConfig(hidden=8), GruScales(48.0, 15.0, 1.0, 6.3, 1.75), 1e4,
                         TorchGru(8).double())
    save(gru, root / "models" / "g", dataset=dataset, report={})
    return root


@pytest.fixture
def wb(ws, capsys):
    """``workbench …`` in this process (no interpreter start-up per call): (exit code, stdout,
    stderr); the SIGTERM handler and warning hook it installs are put back."""
    import signal
    import warnings

    from workbench.cli import main

    saved = signal.getsignal(signal.SIGTERM), warnings.showwarning

    def call(*args, check=True):
        capsys.readouterr()
        rc = main([*map(str, args), "--workspace", str(ws)])
        out = capsys.readouterr()
        if check and rc != 0:
            raise AssertionError(f"workbench {' '.join(map(str, args))} exited {rc}: {out.err}")
        return rc, out.out, out.err

    yield call
    signal.signal(signal.SIGTERM, saved[0])
    warnings.showwarning = saved[1]


def test_float_build_stays_within_its_documented_bound(ws, tmp_path):
    """In closed loop on p753, on a fitted model (an open-loop replay of a float controller
    parts from the double one on its own command history: the module docstring of verify)."""
    from workbench.composition import make_plant
    from workbench.composition.controllers import BuildContext, build_controller
    from workbench.export.run import verification_reference
    from workbench.models.artifacts import load

    plant = make_plant("p753")
    reference, settle_n, _ = verification_reference(plant, load(ws / "models" / "n"), 3000)
    ctl = build_controller("nmpc", BuildContext(plant=plant, reference=reference,
                                                settle_n=settle_n, model=load(ws / "models" / "n")))
    gen = controller_sources(ctl, precision="float")
    binding = compiled(gen, tmp_path)
    assert binding.dtype == "float32"
    result = V.verify_closed_loop(ctl, binding, gen, plant, reference, settle_n=settle_n,
                                  seed=1, steps=3000, precision="float")
    assert result["passed"] and result["max_rel_diff"] > 1e-9, result  # float, near double
    assert abs(result["rms_ratio"] - 1) < 0.05


def test_export_nmpc_verifies_and_its_loop_example_tracks(ws, wb, tmp_path):
    out = json.loads(wb("export", "--controller", "nmpc", "--model", "models/n", "--target",
                        "c", "--out", "export/nmpc", "--steps", "3000", "--json")[1])
    folder = ws / "export" / "nmpc"
    assert out["verified"]["max_rel_diff"] <= 1e-9 and out["verified"]["steps"] == 3000
    assert {p.name for p in folder.glob("*.[ch]")} >= {"wb_nmpc.c", "wb_nmpc.h", "wb_narmax.c",
                                                        "wb_narmax.h", "wb_linalg.c",
                                                        "wb_real.h"}
    assert "Verified at export" in (folder / "README.md").read_text()
    exe = tmp_path / "loop"
    subprocess.run([CC, "-std=c99", "-O2", "-I", str(folder), str(folder / "examples/loop.c"),
                    *[str(p) for p in folder.glob("*.c")], "-lm", "-o", str(exe)], check=True)
    line = subprocess.run([str(exe), "2", "0"], capture_output=True, text=True,
                          check=True).stdout
    rms_um = float(line.split("rms_um")[1].split()[0])
    text = (folder / "examples/loop.c").read_text()
    lo, hi = (float(text.split(f"#define REF_{e}_UM ")[1].split()[0]) for e in ("LO", "HI"))
    # the NMPC on its own (crudely fitted) model's free run: holding still would score ~7 um
    assert rms_um < (hi - lo) / 20
    (tmp_path / "simstruc.h").write_text(SIMSTRUC_STANDIN)  # MATLAB's headers are not here:
    (tmp_path / "simulink.c").write_text("")  # stand-ins, for a syntax check only
    proc = subprocess.run([CC, "-std=c99", "-Wall", "-fsyntax-only", "-DMATLAB_MEX_FILE", "-I",
                           str(tmp_path), "-I", str(folder),
                           str(folder / "examples/sfun_wb_nmpc.c")], capture_output=True,
                          text=True)
    assert proc.returncode == 0, proc.stderr


def test_trial_with_the_c_backend_is_the_numba_trial(wb):
    def trial(*extra):
        return json.loads(wb("trial", "--plant", "p753", "--controller", "nmpc", "--model",
                             "models/n", "--reference", "sine", "--frequency", "10",
                             "--amplitude", "2", "--offset", "4", "--duration", "0.1", "--seed",
                             "3", "--out", f"runs/t{len(extra)}.mcap", "--json", *extra)[1])

    numba, c = trial(), trial("--backend", "c")
    assert c["controller"]["backend"] == "c" and "backend" not in numba["controller"]
    assert c["status"] == numba["status"] == "completed"
    assert c["rmse"] == numba["rmse"] and c["max"] == numba["max"]


def test_bad_exports_are_refused_with_one_line(ws, wb):
    cases = [
        (["models/g", "--target", "c", "--out", "export/x"], "gru model, which has no C form"),
        (["models/n", "--target", "vhdl", "--out", "export/x"], "unknown --target 'vhdl'"),
        (["--controller", "iftsmc", "--model", "models/g", "--target", "c", "--out", "x"],
         "iftsmc controller has no C form"),
        (["--controller", "pid", "--target", "c", "--out", "x"], "--set kp=… ki=…"),
        (["models/n", "--target", "npz", "--float", "--out", "x.npz"], "keep the weights in"),
    ]
    for args, message in cases:
        rc, _, err = wb("export", *args, check=False)
        assert rc == 2 and message in err, (args, err)
        assert len(err.strip().splitlines()) == 1
    assert not (ws / "export" / "x").exists()


def test_a_missing_compiler_is_named_and_no_compile_writes_the_sources(ws, wb, monkeypatch):
    monkeypatch.setenv("CC", "/nonexistent/cc")
    base = ("export", "models/n", "--target", "c", "--out", "export/nc")
    rc, _, err = wb(*base, check=False)
    assert rc == 2 and "'/nonexistent/cc' (named by $CC)" in err and "--no-compile" in err
    assert not (ws / "export" / "nc").exists()
    rc, out, _ = wb(*base, "--no-compile", "--json")
    assert rc == 0 and json.loads(out)["verified"] is None
    assert (ws / "export" / "nc" / "wb_narmax.c").is_file()
    assert "Not verified" in (ws / "export" / "nc" / "README.md").read_text()
    rc, _, err = wb(*base, check=False)
    assert rc == 2 and "pass --force" in err


def test_onnx_exports_match_their_models(ws, wb):
    import onnxruntime as ort

    from workbench.models.artifacts import load

    for name, bound in (("n", 1e-9), ("g", 1e-5)):
        out = json.loads(wb("export", f"models/{name}", "--target", "onnx", "--out",
                            f"export/{name}.onnx", "--steps", "3000", "--json")[1])
        assert out["verified"]["max_abs_diff"] <= bound and out["verified"]["steps"] == 3000
    gru = load(ws / "models" / "g")
    sess = ort.InferenceSession(str(ws / "export" / "g.onnx"))
    x = (48 + 15 * np.sin(np.linspace(0, 30, 600))).astype(np.float32)[None]
    h0 = np.zeros((1, 1, 8), np.float32)
    whole = sess.run(["y"], {"x": x, "x_prev": x[:, :1], "h0": h0})[0]
    first, h = sess.run(["y", "h_n"], {"x": x[:, :250], "x_prev": x[:, :1], "h0": h0})
    second = sess.run(["y"], {"x": x[:, 250:], "x_prev": x[:, 249:250], "h0": h})[0]
    np.testing.assert_allclose(np.c_[first, second], whole, atol=1e-6)  # streaming
    np.testing.assert_allclose(whole[0], gru.simulate(x[0].astype(np.float64)), atol=1e-5)


def test_npz_and_mat_hold_what_the_documented_recursion_needs(ws, wb):
    from scipy.io import loadmat

    from workbench.export.weights import narmax_from_fields
    from workbench.models.artifacts import load

    for target in ("npz", "mat"):
        out = json.loads(wb("export", "models/n", "--target", target, "--out",
                            f"export/n.{target}", "--steps", "2000", "--json")[1])
        assert out["verified"]["max_rel_diff"] <= 1e-9
    fields = loadmat(ws / "export" / "n.mat")
    assert "tanh(W1*v + b1)" in str(fields["doc"][0])
    model = load(ws / "models" / "n")
    u = 48 + 10 * np.sin(np.linspace(0, 12, 800))
    y = np.full(u.size, 6.0)
    with np.load(ws / "export" / "n.npz") as data:
        f = {k: data[k] if data[k].dtype.kind != "U" else str(data[k]) for k in data}
    np.testing.assert_allclose(narmax_from_fields(f, u, y), model.simulate(u, y_init=y),
                               rtol=0, atol=1e-12)
    f["du_std"] = f["du_std"] * 1.001  # a wrong field: the check sees it
    assert np.abs(narmax_from_fields(f, u, y) - model.simulate(u, y_init=y)).max() > 1e-6


SIMSTRUC_STANDIN = """/* a stand-in for MATLAB's simstruc.h: the declarations the S-function uses */
typedef double real_T; typedef int int_T; typedef int int32_T;
typedef struct SimStruct_tag SimStruct;
typedef struct mxArray_tag mxArray;
enum { SS_UINT8, SS_INT32 };
#define SS_OPTION_EXCEPTION_FREE_CODE 1
int ssGetNumSFcnParams(SimStruct *); int ssGetSFcnParamsCount(SimStruct *);
void ssSetNumSFcnParams(SimStruct *, int); void ssSetNumContStates(SimStruct *, int);
void ssSetNumDiscStates(SimStruct *, int); int ssSetNumInputPorts(SimStruct *, int);
void ssSetInputPortWidth(SimStruct *, int, int);
void ssSetInputPortDirectFeedThrough(SimStruct *, int, int);
void ssSetInputPortRequiredContiguous(SimStruct *, int, int);
int ssSetNumOutputPorts(SimStruct *, int); void ssSetOutputPortWidth(SimStruct *, int, int);
void ssSetNumSampleTimes(SimStruct *, int); void ssSetNumDWork(SimStruct *, int);
void ssSetDWorkWidth(SimStruct *, int, int); void ssSetDWorkDataType(SimStruct *, int, int);
void ssSetOptions(SimStruct *, int); void ssSetSampleTime(SimStruct *, int, double);
void ssSetOffsetTime(SimStruct *, int, double); void *ssGetDWork(SimStruct *, int);
const real_T *ssGetInputPortRealSignal(SimStruct *, int);
real_T *ssGetOutputPortRealSignal(SimStruct *, int);
const mxArray *ssGetSFcnParam(SimStruct *, int); double mxGetScalar(const mxArray *);
"""
