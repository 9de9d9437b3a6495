"""The order a run takes: every stage as soon as the stages it depends on are done.

All bookkeeping — cache, ownership, run.json — stays in this process, single-threaded; only
the commands run elsewhere (`workbench.executor.CommandPool`: ``--jobs`` worker processes here,
or Ray workers, each running the CLI's ``main`` for one stage after another). A stage that is
the only one ready while nothing else runs runs in this process, its output live on the
console, as a serial run does. A failed stage stops only the stages
that depend on it; the rest completes, and the run then fails naming every failed stage.
Ctrl-C passes to the running commands (each closes its outputs), cancels what has not
started, and keeps what finished cached.
"""

from __future__ import annotations

import contextlib
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING

from workbench.executor import CommandPool, ExecutorSpec, RaySession, check_shared
from workbench.pipeline.artifacts import dependencies
from workbench.pipeline.recipe_model import Stage
from workbench.pipeline.results import StageFailed, StageResult
from workbench.workspace import Workspace

if TYPE_CHECKING:
    from workbench.pipeline.runner import Runner


@contextlib.contextmanager
def command_pool(spec: ExecutorSpec, ws: Workspace) -> Iterator[CommandPool | None]:
    """The pool a run's commands go to (None: one at a time, in this process). For Ray:
    connected or started, and the workspace proven visible to every node, before any stage
    runs."""
    if spec.serial:
        yield None
        return
    if spec.kind == "local":
        pool = CommandPool(spec, cwd=Path.cwd())
        try:
            yield pool
        finally:
            pool.close()
        return
    with RaySession(spec) as session:
        check_shared(session, ws.root)
        yield CommandPool(spec, cwd=Path.cwd(), session=session)


class _Progress:
    """One line of done / running / failed counts: rewritten in place on a terminal, a line
    per event in a log."""

    def __init__(self, total: int, echo):
        self.total, self.echo = total, echo
        self.tty = echo is print and sys.stdout.isatty()

    def show(self, done: int, running: int, failed: int, event: str) -> None:
        line = (f"  [{done}/{self.total} done · {running} running · {failed} failed] {event}")
        if self.tty:
            sys.stdout.write("\r\033[K" + line)
            sys.stdout.flush()
        else:
            self.echo(line)

    def close(self) -> None:
        if self.tty:
            sys.stdout.write("\n")


class Schedule:
    """One run of ``stages`` through ``runner``: ``run()`` returns when every stage is done,
    failed, or blocked by a failure, and raises `StageFailed` naming the failed ones."""

    def __init__(self, runner: Runner, stages: list[Stage], results: dict[str, StageResult],
                 run_dir: Path, *, forced: bool, echo, save: Callable[[str], None],
                 pool: CommandPool | None):
        self.runner, self.stages, self.results, self.run_dir = runner, stages, results, run_dir
        self.forced, self.echo, self.save, self.pool = forced, echo, save, pool
        self.deps = dependencies(stages, runner.io)
        self.pending = list(stages)
        self.prepared: set[str] = set()
        self.running: dict[str, tuple[Stage, float]] = {}
        self.ok: set[str] = set()
        self.failures: dict[str, str] = {}
        self.progress = _Progress(len(stages), echo)

    def run(self) -> None:
        try:
            while self.pending or self.running:
                if not self._step():
                    self._collect(self.pool.wait(0.2) if self.pool is not None else [])
        except KeyboardInterrupt:
            if self.pool is not None and len(self.pool):
                self.echo("interrupted: stopping the running stages (each closes its outputs)")
                self._collect(self.pool.interrupt())
            raise
        finally:
            self.progress.close()
        if self.failures:
            raise StageFailed(self._summary())

    def _count(self, event: str) -> None:
        done = len(self.ok) + len(self.failures)
        self.progress.show(done, len(self.running), len(self.failures), event)

    def _ready(self) -> list[Stage]:
        """Block what depends on a failure; the stages whose dependencies all succeeded."""
        for stage in list(self.pending):
            failed = [d for d in self.deps[stage.name] if d in self.failures]
            if failed:
                self.pending.remove(stage)
                self.failures[stage.name] = f"not run: it depends on {failed[0]!r}, which failed"
                self.results[stage.name].status = "not run"
        return [s for s in self.pending if self.deps[s.name] <= self.ok]

    def _step(self) -> bool:
        """Do one thing that needs no waiting; False if there is nothing but to wait."""
        ready = self._ready()
        to_run = []
        for stage in ready:
            result = self.results[stage.name]
            if stage.background:
                return self._serve(stage, result)
            if stage.name not in self.prepared:
                self._announce(stage)
                self.prepared.add(stage.name)
                if self.runner.prepare(stage, result, self.run_dir, forced=self.forced,
                                       echo=self.echo):
                    self.pending.remove(stage)
                    self.ok.add(stage.name)
                    self.save("running")
                    self._count(f"{stage.name}: cached")
                    return True
            to_run.append(stage)
        if not to_run:
            return False
        alone = not self.running and len(to_run) == 1
        if self.pool is None or (alone and self.pool.spec.kind == "local"):
            return self._inline(to_run[0])  # nothing to overlap with: run it here, live
        launched = False
        for stage in to_run[:self.pool.slots]:
            self.pending.remove(stage)
            log = self.runner.log_path(self.run_dir, stage)
            self.pool.submit(stage.name, self.runner.execute, self.runner._argv(stage, force=True),
                             log)
            self.running[stage.name] = (stage, time.perf_counter())
            self._count(f"{stage.name}: started")
            launched = True
        return launched

    def _announce(self, stage: Stage) -> None:
        i = self.stages.index(stage) + 1
        self.echo(f"[{i}/{len(self.stages)}] {stage.name}: "
                  f"{' '.join(self.results[stage.name].command)}")

    def _serve(self, stage: Stage, result: StageResult) -> bool:
        self.pending.remove(stage)
        self._announce(stage)
        try:
            self.runner._serve(stage, result, self.run_dir, self.echo)
            self.ok.add(stage.name)
        except StageFailed as exc:
            self.failures[stage.name] = str(exc)
        self.save("running")
        return True

    def _inline(self, stage: Stage) -> bool:
        self.pending.remove(stage)
        result = self.results[stage.name]
        code = self.runner.inline(stage, result, self.run_dir)
        self._done(stage, result, code)
        if code == 130:
            raise KeyboardInterrupt
        return True

    def _collect(self, finished: list[tuple[str, int]]) -> None:
        for name, code in finished:
            stage, t0 = self.running.pop(name)
            result = self.results[name]
            result.seconds = time.perf_counter() - t0
            result.stdout = self.runner.log_path(self.run_dir, stage).read_text(errors="replace")
            self._done(stage, result, code)

    def _done(self, stage: Stage, result: StageResult, code: int) -> None:
        why = self.runner.finish(stage, result, self.run_dir, code)
        if why is None:
            self.ok.add(stage.name)
            self._count(f"{stage.name}: done in {result.seconds:.1f} s")
        else:
            self.failures[stage.name] = why
            what = "interrupted" if code == 130 else f"FAILED (exit {code})"
            self._count(f"{stage.name}: {what}, see "
                        f"{self.runner.ws.relative(self.runner.log_path(self.run_dir, stage))}")
        self.save("running")

    def _summary(self) -> str:
        failed = {n: w for n, w in self.failures.items() if self.results[n].status != "not run"}
        blocked = [n for n in self.failures if n not in failed]
        if len(failed) == 1:
            (name, why), = failed.items()
            later = f"; {len(blocked)} stage(s) after it not run" if blocked else ""
            return (f"{why}{later}. Earlier stages stay cached: fix it and run again, or "
                    f"`--from {name}`")
        names = ", ".join(repr(n) for n in failed)
        return (f"{len(failed)} stages failed: {names} (each one's output is in "
                f"{self.runner.ws.relative(self.run_dir / 'logs')}/)"
                + (f"; {len(blocked)} stage(s) depending on them not run" if blocked else "")
                + ". Every other stage completed and is cached: fix them and run again")
