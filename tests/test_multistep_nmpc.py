"""The delay-robust multi-step NMPC of `000_…`: its kernels are the identified network and its
exact Jacobian, Algorithm 1 lowers the criterion, the EKF trusts the model when the reading
goes stale, and the controller runs trials on the delayed 250 Hz preset."""

import json

import numpy as np
import pytest
from conftest import run_cli

from workbench.control.base import Limits
from workbench.control.multistep import MultistepConfig, MultistepNmpc
from workbench.control.multistep_kernels import forward, solve
from workbench.datasets import DatasetVersion
from workbench.models import artifacts
from workbench.workspace import Workspace


@pytest.fixture(scope="module")
def ws(tmp_path_factory):
    root = tmp_path_factory.mktemp("multistep")
    run_cli("acquire", "--plant", "selfsensing250", "--excitation", "multisine", "--band",
            "0.2:20", "--duration", "40", "--seed", "21", "--out", "runs/ss.mcap",
            "--workspace", root)
    run_cli("datasets", "create", "ss", "--from", "runs/ss.mcap", "--workspace", root)
    run_cli("train", "multistep", "--dataset", "ss", "--max-iter", "1500", "--out",
            "models/ms", "--workspace", root, timeout=600)
    return Workspace.resolve(root)


def _net(m):
    lags = np.array([lag for _, lag in m.config.terms])
    is_y = np.array([c == "displacement" for c, _ in m.config.terms])
    return m.W1, m.b1, m.W2, m.b2, m.t_std, m.x_mean, m.x_std, lags, is_y


def test_the_kernel_is_the_network_and_its_jacobian_is_exact(ws):
    m = artifacts.load(ws.models / "ms")
    seg = next(DatasetVersion.open("ss", ws).split("test").segments(["command", "displacement"]))
    u, y = seg["command"], seg["displacement"]
    X, _ = m.rows({"command": u, "displacement": y})
    inc = m.forward(X)
    j = 300
    first = max(lag for _, lag in m.config.terms)
    yh, uh, U = y[j - np.arange(3)], u[j - np.arange(2)], u[j + 1:j + 4].copy()
    f, Jf = np.empty(3), np.empty((3, 3))
    forward(*_net(m), yh, uh, U, f, Jf)
    np.testing.assert_allclose(f, y[j] + inc[j - first], rtol=0, atol=1e-12)
    for i in range(3):
        U2 = U.copy()
        U2[i] += 1e-5
        f2 = np.empty(3)
        forward(*_net(m), yh, uh, U2, f2, np.empty((3, 3)))
        np.testing.assert_allclose((f2 - f) / 1e-5, Jf[:, i], rtol=1e-4, atol=1e-8)
    R = f + 0.3  # a reference the current guess misses
    out = np.empty(4)
    solve(*_net(m), yh, uh, U, R, uh[0], 0.3, 1e-3, 0.0, 60.0, 5, 1e-12, out)
    assert out[1] < out[0] and 0.0 <= U.min() and U.max() <= 60.0


def test_the_ekf_trusts_the_model_when_the_reading_goes_stale(ws):
    m = artifacts.load(ws.models / "ms")
    ctl = MultistepNmpc(m, Limits(0.0, 60.0), MultistepConfig())
    ctl.reset(measurement=5.0, command=20.0)
    ctl.pred = 5.4  # the model expects the stage to have moved
    ctl.uh[0], ctl.u_prev2 = 22.0, 20.0  # the command did move …
    fused = ctl._fuse(5.0)  # … the reading did not
    assert ctl.internals["r_noise"] > 0.5 and fused == pytest.approx(5.4, abs=0.01)
    ctl.reset(measurement=5.0, command=20.0)
    ctl.pred = 5.4
    fused = ctl._fuse(5.0)  # nothing moved: the sensor is believed
    assert fused == pytest.approx(5.0, abs=0.05)


def test_a_trial_with_its_internals_and_an_ablation(ws):
    for extra in ([], ["--set", "ekf=false", "--set", "gc=0"]):
        out = run_cli("trial", "--plant", "selfsensing250", "--controller", "nmpc-multistep",
                      "--model", "models/ms", "--reference", "sine", "--frequency", "1",
                      "--amplitude", "4", "--offset", "5", "--duration", "2", "--seed", "1",
                      "--out", "runs/ms.mcap", "--force", "--json", *extra, "--workspace",
                      ws.root)
        result = json.loads(out.stdout)
        assert result["status"] == "completed" and result["rmse"] < 1.0
    bad = run_cli("trial", "--plant", "selfsensing250", "--controller", "nmpc-multistep",
                  "--reference", "sine", "--frequency", "1", "--amplitude", "4", "--offset",
                  "5", "--duration", "0.1", "--out", "runs/x.mcap", "--workspace", ws.root,
                  check=False)
    assert bad.returncode == 2 and "multistep" in bad.stderr
