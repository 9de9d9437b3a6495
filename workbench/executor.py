"""Where independent tasks run: in this process, in a local pool of processes, or on Ray.

Every sweep in the workbench is a set of independent tasks, each a pure function of its request
and seed: the cells of a recipe matrix and the pipeline stages whose inputs are ready (each a
`workbench` command line), the cells of `compare` and a tuner's ensemble evaluations (each a
Python call). So where they run changes only how long they take, never what they compute.

- ``local`` (the default, nothing to start): ``--jobs N`` worker processes on this machine, a
  `concurrent.futures.ProcessPoolExecutor` with the ``spawn`` context (numba's and torch's
  threads do not survive a ``fork``). A worker stays up for the next task, so its imports and
  compiled kernels are paid once (a fresh ``python -m workbench trial`` costs ~3.5 s of CPU
  before its first step; the trial itself, a fraction of that).
- ``ray``: a local Ray started on demand with ``num_cpus = N``; ``ray://HOST:PORT``: an existing
  cluster, whose workers must see the workspace at the same path (`check_shared` proves it with
  a probe file read on every node).

`map_calls` is the door for Python calls (`workbench.comparing`, and the tuners' ensembles:
``for i, value in map_calls(fn, items, spec): …``); `CommandPool` the one for command lines
(`workbench.pipeline.runner`). This module imports nothing of the workbench but its errors,
and Ray only when asked for.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import io
import multiprocessing
import os
import signal
import socket
import threading
import time
import uuid
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from workbench.errors import ConfigError, WorkbenchError

RAY_INSTALL = "pip install 'workbench[ray]' (or: pip install ray)"


class TasksFailed(WorkbenchError, RuntimeError):
    """Some tasks of a sweep failed; the others completed. ``failures`` names each."""

    def __init__(self, message: str, failures: Sequence[tuple[Any, BaseException]] = ()):
        super().__init__(message)
        self.failures = list(failures)


WORKER_ENV = "WORKBENCH_WORKER"  # set in a worker running a command: its own sweeps default to 1


def default_jobs() -> int:
    """The cores this process may use (its CPU affinity, else ``os.cpu_count()``); 1 inside a
    worker of a sweep (a `compare` stage of a parallel pipeline), whose pool already fills
    them — an explicit ``--jobs`` still holds there."""
    if os.environ.get(WORKER_ENV):
        return 1
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


@dataclass(frozen=True)
class ExecutorSpec:
    """How to run a sweep's tasks: ``kind`` is ``local`` or ``ray``; ``jobs`` the tasks at
    once (Ray's ``num_cpus`` for a local Ray); ``address`` a ``ray://HOST:PORT`` cluster or
    None (Ray started here on demand)."""

    kind: str = "local"
    jobs: int = 1
    address: str | None = None

    @property
    def serial(self) -> bool:
        return self.kind == "local" and self.jobs == 1

    def describe(self) -> str:
        if self.kind == "local":
            return f"{self.jobs} local process{'es' if self.jobs > 1 else ''}"
        return f"Ray at {self.address}" if self.address else f"a local Ray of {self.jobs} CPUs"


def parse_executor(text: str | None, jobs: int | None) -> ExecutorSpec:
    """``--executor`` and ``--jobs`` as typed: ``local`` (default), ``ray``, ``ray://HOST:PORT``.

    Raises `ConfigError` (exit 2) for anything else, or for ``--jobs`` below 1.
    """
    if jobs is not None and jobs < 1:
        raise ConfigError(f"--jobs {jobs}: give 1 or more tasks at once (1 runs them in order)")
    n = default_jobs() if jobs is None else jobs
    if text in (None, "", "local"):
        return ExecutorSpec("local", n)
    if text == "ray":
        return ExecutorSpec("ray", n)
    if text.startswith("ray://"):
        host, _, port = text[len("ray://"):].rpartition(":")
        if not host or not port.isdigit():
            raise ConfigError(f"--executor {text}: write a Ray cluster as ray://HOST:PORT, e.g. "
                              "ray://head.lab:10001")
        return ExecutorSpec("ray", n, text)
    raise ConfigError(f"--executor {text!r}: choose local (a pool of --jobs processes here), ray "
                      "(a local Ray started on demand) or ray://HOST:PORT (a running cluster)")


# -- Ray ---------------------------------------------------------------------------------------
def ray_module():
    """``import ray``, or a `ConfigError` saying how to install it."""
    try:
        import ray
    except ImportError:
        raise ConfigError(f"--executor ray needs Ray, which is not installed: {RAY_INSTALL}"
                          ) from None
    return ray


def check_reachable(address: str, timeout_s: float = 3.0) -> None:
    """Refuse a ``ray://HOST:PORT`` nothing answers on, before anything runs (a TCP connect;
    ``ray.init`` itself would wait much longer before failing)."""
    host, _, port = address[len("ray://"):].rpartition(":")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s):
            pass
    except OSError as exc:
        reason = getattr(exc, "strerror", None) or str(exc) or type(exc).__name__
        raise ConfigError(f"--executor {address}: no Ray cluster answers at {host}:{port} "
                          f"({reason}); start one (`ray start --head`) or check the address"
                          ) from None


class RaySession:
    """Ray for the length of a ``with``: connects to ``spec.address``, or starts a local Ray
    of ``spec.jobs`` CPUs (and stops it on leaving). Tasks get ``env`` (default: this process's
    PYTHONPATH and WORKBENCH_HOME, so the workers import the same workbench)."""

    def __init__(self, spec: ExecutorSpec, env: dict[str, str] | None = None):
        self.spec = spec
        self.env = dict(env) if env is not None else {
            k: os.environ[k] for k in ("PYTHONPATH", "WORKBENCH_HOME") if k in os.environ}
        self.ray = None
        self.started = False

    def __enter__(self) -> RaySession:
        ray = ray_module()
        if self.spec.address:
            check_reachable(self.spec.address)
        runtime_env = {"env_vars": self.env} if self.env else None
        if not ray.is_initialized():
            if self.spec.address:  # a client of a running cluster: its own settings hold
                try:
                    ray.init(address=self.spec.address, runtime_env=runtime_env)
                except Exception as exc:  # noqa: BLE001 — version mismatch, refused, …
                    raise ConfigError(f"--executor {self.spec.address}: cannot connect to Ray "
                                      f"there: {type(exc).__name__}: {exc}") from None
            else:
                ray.init(num_cpus=self.spec.jobs, include_dashboard=False, log_to_driver=False,
                         runtime_env=runtime_env, logging_level="ERROR")
            self.started = True
        self.ray = ray
        return self

    def __exit__(self, *exc) -> None:
        if self.started and self.ray is not None:
            self.ray.shutdown()


def _read_probe(path: str) -> str | None:
    try:
        return Path(path).read_text()
    except OSError:
        return None


def check_shared(session: RaySession, workspace: Path, timeout_s: float = 60.0) -> None:
    """Refuse a workspace some Ray node cannot see at the same path: write a probe file with a
    random token into it and read it back by a task pinned to each alive node.

    On a local Ray every node is this machine, so it passes; on a cluster, put the workspace
    on a path every node mounts (NFS, a shared volume) at the same place.
    """
    ray = session.ray
    from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

    token = uuid.uuid4().hex
    Path(workspace).mkdir(parents=True, exist_ok=True)
    probe = Path(workspace) / f".workbench-probe-{token}"
    probe.write_text(token)
    try:
        read = ray.remote(num_cpus=0)(_read_probe)
        nodes = [n for n in ray.nodes() if n.get("Alive")]
        refs = {read.options(scheduling_strategy=NodeAffinitySchedulingStrategy(
            n["NodeID"], soft=False)).remote(str(probe)): n for n in nodes}
        for ref, node in refs.items():
            if ray.get(ref, timeout=timeout_s) != token:
                raise ConfigError(f"workspace {workspace} is not visible to the Ray node "
                                  f"{node.get('NodeManagerAddress', node['NodeID'])}: put it on "
                                  "a path every node mounts at the same place (NFS, a shared "
                                  "volume) and pass --workspace")
    finally:
        probe.unlink(missing_ok=True)


# -- Python calls --------------------------------------------------------------------------------
def _init_worker() -> None:
    """A pool worker: its own process group, so a terminal's Ctrl-C reaches the parent only,
    which passes it on once to the workers (`_interrupt_pool`); idle, it ignores SIGINT."""
    os.setpgrp()
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _interruptible(fn: Callable, *args) -> Any:
    """``fn(*args)`` in a pool worker, with Ctrl-C (as KeyboardInterrupt) on while it runs."""
    main = threading.current_thread() is threading.main_thread()
    if main:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        return fn(*args)
    finally:
        if main:
            signal.signal(signal.SIGINT, signal.SIG_IGN)


def _spawn_pool(jobs: int) -> cf.ProcessPoolExecutor:
    return cf.ProcessPoolExecutor(max_workers=jobs, initializer=_init_worker,
                                  mp_context=multiprocessing.get_context("spawn"))


def _interrupt_pool(pool: cf.ProcessPoolExecutor) -> None:
    """SIGINT to each worker: a running task gets KeyboardInterrupt and closes its outputs."""
    for pid in list(getattr(pool, "_processes", None) or {}):  # pid -> process; no public API
        with contextlib.suppress(OSError):
            os.kill(pid, signal.SIGINT)


def map_calls(fn: Callable[[Any], Any], items: Iterable[Any], spec: ExecutorSpec, *,
              session: RaySession | None = None) -> Iterator[tuple[int, Any]]:
    """``(i, fn(items[i]))`` as each call finishes, in completion order (serially: in order).

    ``fn`` must be a module-level function and ``items`` picklable for a pool or Ray. A call
    that raises fails only itself: the others run on, and at the end `TasksFailed` (exit 1)
    names the failed indices with their errors — unless every call failed, when the first
    error is raised as itself (a bad request is refused the same way serially and in parallel).
    Ctrl-C stops the running calls (each sees KeyboardInterrupt), cancels the rest and raises
    `KeyboardInterrupt`.
    """
    items = list(items)
    failures: list[tuple[int, BaseException]] = []
    if spec.serial or len(items) <= 1 and spec.kind == "local":
        for i, item in enumerate(items):
            yield i, fn(item)  # serially, an error stops the sweep as it always did
        return
    done = _ray_calls(fn, items, spec, session) if spec.kind == "ray" else _pool_calls(
        fn, items, spec)
    for i, value, error in done:
        if error is not None:
            failures.append((i, error))
        else:
            yield i, value
    if failures and len(failures) == len(items):
        raise failures[0][1]
    if failures:
        named = "; ".join(f"task {i}: {type(e).__name__}: {e}" for i, e in failures[:5])
        raise TasksFailed(f"{len(failures)} of {len(items)} tasks failed ({named}); the others "
                          "completed", failures)


def _pool_calls(fn, items, spec):
    pool = _spawn_pool(min(spec.jobs, len(items)))
    try:
        futures = {pool.submit(_interruptible, fn, item): i for i, item in enumerate(items)}
        for future in cf.as_completed(futures):
            error = future.exception()
            if isinstance(error, KeyboardInterrupt):
                raise KeyboardInterrupt
            yield futures[future], None if error else future.result(), error
    except BaseException:  # Ctrl-C or the caller stopped: what has not started never will
        for future in futures:
            future.cancel()
        _interrupt_pool(pool)
        pool.shutdown(wait=True, cancel_futures=True)
        raise
    pool.shutdown(wait=True)


def _ray_calls(fn, items, spec, session):
    own = session is None
    session = session or RaySession(spec).__enter__()
    ray = session.ray
    try:
        remote = ray.remote(num_cpus=1, max_retries=0)(fn)
        refs = {remote.remote(item): i for i, item in enumerate(items)}
        waiting = list(refs)
        try:
            while waiting:
                ready, waiting = ray.wait(waiting, num_returns=1)
                try:
                    yield refs[ready[0]], ray.get(ready[0]), None
                except ray.exceptions.RayTaskError as exc:  # the task's own error, as raised
                    yield refs[ready[0]], None, getattr(exc, "cause", None) or exc
        except BaseException:
            for ref in waiting:
                ray.cancel(ref, force=True)
            raise
    finally:
        if own:
            session.__exit__(None, None, None)


# -- command lines -------------------------------------------------------------------------------
def _logged(execute: Callable[[list[str]], int], argv: list[str], cwd: str,
            log_path: str | None) -> tuple[int, str]:
    """``execute(argv)`` (the CLI's ``main``) in a worker, its console output to ``log_path``
    (or returned, for Ray): (exit code, output or "")."""
    os.chdir(cwd)
    os.environ[WORKER_ENV] = "1"
    sink = open(log_path, "w") if log_path else io.StringIO()  # noqa: SIM115 — closed below
    try:
        with contextlib.redirect_stdout(sink), contextlib.redirect_stderr(sink):
            try:
                code = _interruptible(execute, list(argv))
            except SystemExit as exc:
                code = exc.code if isinstance(exc.code, int) else 2
            except KeyboardInterrupt:
                code = 130
        return code, "" if log_path else sink.getvalue()
    finally:
        sink.close()


class CommandPool:
    """Up to ``spec.jobs`` command lines at once, each ``execute(argv)`` (the CLI's ``main``)
    in a worker process that stays up for the next one (here a ``spawn`` process pool, or Ray
    workers), so the imports and compiled kernels are paid once per worker, not per command.
    The caller keeps all bookkeeping: it `submit`\\ s a command under a key and `wait`\\ s for
    finished ones; each one's console output goes to its log file."""

    def __init__(self, spec: ExecutorSpec, *, cwd: Path, session: RaySession | None = None):
        self.spec, self.cwd, self.session = spec, Path(cwd), session
        self.tasks: dict[Any, tuple[str, Path]] = {}  # future or Ray ref -> (key, log)
        self.pool = None
        self.remote = None
        if spec.kind == "ray":
            if session is None:
                raise ValueError("a Ray CommandPool needs a RaySession")
            self.remote = session.ray.remote(num_cpus=1, max_retries=0)(_logged)

    @property
    def slots(self) -> int:
        return self.spec.jobs - len(self)

    def __len__(self) -> int:
        return len(self.tasks)

    def submit(self, key: str, execute: Callable[[list[str]], int], argv: list[str],
               log_path: Path) -> None:
        """Start ``execute(argv)``; its console output goes to ``log_path``."""
        if self.remote is not None:
            ref = self.remote.remote(execute, list(argv), str(self.cwd), None)
            self.tasks[ref] = (key, log_path)
            return
        if self.pool is None:
            self.pool = _spawn_pool(self.spec.jobs)
        future = self.pool.submit(_logged, execute, list(argv), str(self.cwd), str(log_path))
        self.tasks[future] = (key, log_path)

    def wait(self, timeout_s: float = 0.2) -> list[tuple[str, int]]:
        """The commands that finished within ``timeout_s``: (key, exit code)."""
        if not self.tasks:
            return []
        if self.remote is not None:
            ready, _ = self.session.ray.wait(list(self.tasks), num_returns=len(self.tasks),
                                             timeout=timeout_s)
        else:
            ready, _ = cf.wait(list(self.tasks), timeout=timeout_s,
                               return_when=cf.FIRST_COMPLETED)
        return [self._result(t) for t in ready]

    def _result(self, task) -> tuple[str, int]:
        key, log_path = self.tasks.pop(task)
        try:
            if self.remote is not None:
                code, text = self.session.ray.get(task)
                log_path.write_text(text)
            else:
                code, _ = task.result()
        except BaseException as exc:  # the worker died (killed, out of memory) or was cancelled
            with open(log_path, "a") as log:
                log.write(f"error: the worker running this stage failed: "
                          f"{type(exc).__name__}: {exc}\n")
            code = 130 if isinstance(exc, (KeyboardInterrupt, cf.CancelledError)) else 1
        return key, code

    def interrupt(self, grace_s: float = 60.0) -> list[tuple[str, int]]:
        """Ctrl-C: KeyboardInterrupt in each running command (it closes its outputs and exits
        130), then wait up to ``grace_s`` for them; returns what finished, as `wait`."""
        if self.remote is not None:
            for ref in self.tasks:
                self.session.ray.cancel(ref, force=False)  # KeyboardInterrupt in the task
        elif self.pool is not None:
            _interrupt_pool(self.pool)
        finished: list[tuple[str, int]] = []
        deadline = time.monotonic() + grace_s
        while self.tasks and time.monotonic() < deadline:
            finished += self.wait(0.2)
        finished += [(key, 130) for key, _ in self.tasks.values()]
        self.tasks.clear()
        return finished

    def close(self) -> None:
        if self.pool is not None:
            self.pool.shutdown(wait=True, cancel_futures=True)
            self.pool = None
