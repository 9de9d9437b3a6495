"""The executor: Python calls serially, in a spawn pool and on Ray give the same results; a
failed task fails alone, named; bad --jobs/--executor values, a missing Ray, an unreachable
cluster and a workspace a node cannot see are refused before anything runs."""

import socket
import sys

import pytest

from workbench.cli import main
from workbench.errors import ConfigError
from workbench.executor import (ExecutorSpec, TasksFailed, check_reachable, check_shared,
                                map_calls, parse_executor)


def square_or_fail(x: int) -> int:
    if x == 3:
        raise ValueError("three is refused")
    return x * x


def pid_of(_: int) -> int:
    import os
    return os.getpid()


def test_a_pool_returns_what_the_serial_run_returns_and_a_failed_task_fails_alone():
    items = [0, 1, 2, 4, 5]
    serial = dict(map_calls(square_or_fail, items, ExecutorSpec("local", 1)))
    pooled = dict(map_calls(square_or_fail, items, ExecutorSpec("local", 2)))
    assert pooled == serial == {0: 0, 1: 1, 2: 4, 3: 16, 4: 25}

    got = {}
    with pytest.raises(TasksFailed) as info:
        for i, value in map_calls(square_or_fail, [1, 3, 2], ExecutorSpec("local", 2)):
            got[i] = value
    assert got == {0: 1, 2: 4}  # the others completed
    assert "1 of 3 tasks failed (task 1: ValueError: three is refused)" in str(info.value)
    assert info.value.exit_code == 1

    with pytest.raises(ValueError, match="three is refused"):  # all failed: the error itself
        list(map_calls(square_or_fail, [3, 3], ExecutorSpec("local", 2)))


def test_the_pool_runs_in_other_processes():
    import os
    pids = {pid for _, pid in map_calls(pid_of, range(4), ExecutorSpec("local", 2))}
    assert os.getpid() not in pids and 1 <= len(pids) <= 2


@pytest.mark.parametrize("executor, jobs, message", [
    ("dask", None, "--executor 'dask': choose local"),
    ("ray://nohost", None, "write a Ray cluster as ray://HOST:PORT"),
    ("local", 0, "--jobs 0: give 1 or more"),
])
def test_bad_executor_values_are_refused(executor, jobs, message):
    with pytest.raises(ConfigError, match=message):
        parse_executor(executor, jobs)


def test_defaults_are_the_machines_cores_and_ray_spec(monkeypatch):
    import os
    assert parse_executor(None, None).jobs == len(os.sched_getaffinity(0))
    monkeypatch.setenv("WORKBENCH_WORKER", "1")  # a stage inside a sweep's worker
    assert parse_executor(None, None).jobs == 1 and parse_executor(None, 3).jobs == 3
    assert parse_executor("ray://10.0.0.1:10001", 4) == ExecutorSpec("ray", 4,
                                                                     "ray://10.0.0.1:10001")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_an_unreachable_cluster_is_refused_before_anything_runs(tmp_path, capsys):
    port = free_port()  # closed again: nothing listens there
    with pytest.raises(ConfigError, match=f"no Ray cluster answers at 127.0.0.1:{port}"):
        check_reachable(f"ray://127.0.0.1:{port}", timeout_s=1)
    recipe = tmp_path / "r.toml"
    recipe.write_text('[stage.a]\nverb = "acquire"\nduration = 0.1\nout = "runs/a.mcap"\n')
    pytest.importorskip("ray")
    code = main(["run", str(recipe), "--workspace", str(tmp_path / "ws"),
                 "--executor", f"ray://127.0.0.1:{port}"])
    assert code == 2
    assert "no Ray cluster answers" in capsys.readouterr().err
    assert not (tmp_path / "ws" / "runs").exists()


def test_without_ray_installed_executor_ray_says_how_to_install_it(tmp_path, capsys,
                                                                    monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` raises ImportError
    code = main(["compare", "--controllers", "pid", "--references", "sine:1",
                 "--workspace", str(tmp_path), "--executor", "ray"])
    assert code == 2
    err = capsys.readouterr().err
    assert "--executor ray needs Ray" in err and "pip install 'workbench[ray]'" in err
    assert not (tmp_path / "runs").exists()


N1 = "a" * 56  # Ray node ids are 28 bytes in hex


class _FakeRay:
    """Two alive nodes, the second of which reads nothing: a workspace it does not mount."""

    class _Remote:
        def __init__(self, fn):
            self.fn, self.node = fn, None

        def options(self, scheduling_strategy):
            clone = _FakeRay._Remote(self.fn)
            clone.node = scheduling_strategy.node_id
            return clone

        def remote(self, path):
            return (self.node, self.fn(path) if self.node == N1 else None)

    def remote(self, **_):
        return self._Remote

    def nodes(self):
        return [{"NodeID": N1, "Alive": True, "NodeManagerAddress": "10.0.0.1"},
                {"NodeID": "b" * 56, "Alive": True, "NodeManagerAddress": "10.0.0.2"},
                {"NodeID": "c" * 56, "Alive": False}]

    def get(self, ref, timeout=None):
        return ref[1]


def test_a_workspace_some_node_cannot_see_is_refused(tmp_path):
    pytest.importorskip("ray")

    class Session:
        ray = _FakeRay()
    with pytest.raises(ConfigError, match="not visible to the Ray node 10.0.0.2"):
        check_shared(Session(), tmp_path)
    assert not list(tmp_path.glob(".workbench-probe-*"))  # the probe is cleaned up


@pytest.mark.timeout(300)
def test_on_a_local_ray_the_results_are_the_serial_ones(tmp_path):
    pytest.importorskip("ray")
    from workbench.executor import RaySession

    import json

    spec = ExecutorSpec("ray", 2)  # a function the workers can import (not this test module)
    with RaySession(spec) as session:
        check_shared(session, tmp_path)  # one machine: every node sees it
        got = dict(map_calls(json.loads, ["[1]", '{"a": 2}', "3.5"], spec, session=session))
        with pytest.raises(TasksFailed, match="task 1: JSONDecodeError: Expecting"):
            list(map_calls(json.loads, ["1", "{"], spec, session=session))
    assert got == dict(map_calls(json.loads, ["[1]", '{"a": 2}', "3.5"],
                                 ExecutorSpec("local", 1)))
