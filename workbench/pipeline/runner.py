"""Run a recipe's stages, reusing every stage whose inputs and command are unchanged; which
stage waits for which, and what runs side by side (``--jobs``, Ray), is `schedule.Schedule`'s.

A stage's *key* is the SHA-256 of its command line and the content hashes of its inputs. After
a stage succeeds, its key and the hashes of its outputs go to ``runs/<pipeline>/cache.json``;
next time, a stage with the same key whose outputs are still on disk, unmodified, is not
re-run. A failed or interrupted stage records nothing, so it runs again, and everything before
it stays reused. Stages on a real device (``--plant gcs:…``) and inspections (``logs info``…)
always run.

Every run writes ``runs/<pipeline>/<id>/run.json`` after each stage (atomically, so a crash
leaves the run up to its last finished stage), each stage's console output under ``logs/`` and,
at the end, ``report.md``: the stages, their tables, and links to the ``.rrd`` recordings.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import io
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from workbench import __version__
from workbench.executor import CommandPool, ExecutorSpec
from workbench.pipeline.artifacts import Hasher, cacheable, missing_inputs, outputs
from workbench.pipeline.recipe_model import Io, Recipe, RecipeError, Stage, Verb
from workbench.pipeline.report import write_report
from workbench.pipeline.results import StageFailed, StageResult
from workbench.pipeline.schedule import Schedule, command_pool
from workbench.provenance import software
from workbench.workspace import Workspace

Execute = Callable[[list[str]], int]  # runs one command line in-process, returns its exit code


class _Tee(io.TextIOBase):
    """Writes to the console and to a stage's log; reports the console's tty-ness so progress
    bars behave as they would outside a pipeline."""

    def __init__(self, console, *copies):
        self.console, self.copies = console, copies

    def write(self, text: str) -> int:
        self.console.write(text)
        for c in self.copies:
            c.write(text)
        return len(text)

    def flush(self) -> None:
        self.console.flush()
        for c in self.copies:
            c.flush()

    def isatty(self) -> bool:
        return self.console.isatty()


def _write_json(path: Path, data: Any) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(data, indent=2, default=str) + "\n")
    os.replace(tmp, path)


@functools.cache
def code_fingerprint() -> str:
    """SHA-256 over the package's own sources: a checkout edited since the last run, or a new
    release, re-runs what its code computes instead of reusing a result the old code made."""
    root = Path(__file__).resolve().parent.parent
    digest = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        digest.update(path.relative_to(root).as_posix().encode() + b"\0")
        digest.update(path.read_bytes())
    return digest.hexdigest()


def _key(stage: Stage, inputs: dict[str, str | None]) -> str:
    text = json.dumps({"command": stage.argv(), "inputs": inputs, "workbench": __version__,
                       "code": code_fingerprint()}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()


class Runner:
    """Runs a recipe's stages in a workspace; ``execute(argv)`` runs one command line and
    ``verbs`` says what each command accepts, reads and writes."""

    def __init__(self, recipe: Recipe, ws: Workspace, execute: Execute, *,
                 verbs: Mapping[str, Verb]):
        self.recipe, self.ws, self.execute, self.verbs = recipe, ws, execute, verbs
        self.replace_any = False  # `workbench run --force`: replace files it did not write
        self.hasher = Hasher(ws)
        self.home = ws.runs / recipe.name
        self.cache_path = self.home / "cache.json"
        self.servers: list[tuple[str, subprocess.Popen]] = []

    # -- plan --------------------------------------------------------------------------------
    def select(self, *, start: str | None = None, only: str | None = None) -> list[Stage]:
        """The stages to consider: all, from ``start`` on, or ``only`` one, plus the background
        servers before them."""
        if only is None and start is None:
            return list(self.recipe.stages)
        name = only or start
        cell = self.recipe.stage(name).name == name  # else a matrix stage: all its cells
        picked = [i for i, s in enumerate(self.recipe.stages)
                  if (s.name if cell else s.group) == name]
        first = picked[0]
        chosen = ([self.recipe.stages[i] for i in picked] if only
                  else list(self.recipe.stages[first:]))
        servers = [s for s in self.recipe.stages[:first] if s.background]  # what they talk to
        return servers + chosen

    def io(self, stage: Stage) -> Io | None:
        return self.verbs[stage.verb].io

    def accepts(self, verb: str, option: str) -> bool:
        v = self.verbs.get(verb)
        return v is not None and (option in v.options or option in v.runner_options)

    def check(self, stages: Sequence[Stage]) -> None:
        """Refuse a run that writes outside its workspace, or whose inputs are neither on disk
        nor made by an earlier stage."""
        root = self.ws.root.resolve()
        for stage in stages:
            for out in outputs(stage, self.io(stage)):
                if out.startswith("dataset:"):
                    continue
                if not self.ws.output(out).resolve().is_relative_to(root):
                    raise RecipeError(f"{self.recipe.path}:{stage.line}: stage {stage.name!r} "
                                      f"writes {out!r}, outside the workspace {root}; a recipe "
                                      "writes only inside its workspace (use a relative path)")

        def exists(value: str) -> bool:
            return self.hasher.artifact(value) is not None

        if not self.replace_any:
            cache = self._cache()
            for stage in stages:
                if not stage.background and (out := self._foreign(stage, cache)) is not None:
                    raise RecipeError(f"{self.recipe.path}:{stage.line}: stage {stage.name!r} "
                                      f"would replace {out!r}, which this pipeline did not write "
                                      "(or which changed since it did); move it away, or pass "
                                      "--force to `workbench run` to replace it")
        if (gap := missing_inputs(stages, exists, self.io)) is not None:
            stage, value = gap
            raise RecipeError(f"{self.recipe.path}:{stage.line}: stage {stage.name!r} reads "
                              f"{value!r}, which is not in {self.ws.root} and no earlier stage "
                              "writes it")

    def _foreign(self, stage: Stage, cache: dict[str, Any]) -> str | None:
        """The first output of ``stage`` on disk now that this pipeline did not write."""
        entry = cache.get(stage.name, {})
        ours = {**entry.get("owned", {}), **entry.get("outputs", {})}
        for out in outputs(stage, self.io(stage)):
            if out.startswith("dataset:"):
                continue  # a new version never replaces an old one
            now = self.hasher.artifact(out)
            if now is not None and ours.get(out) != now:
                return out
        return None

    def _own(self, stage: Stage) -> None:
        """Record what ``stage`` left on disk as this pipeline's, whatever its exit."""
        cache = self._cache()
        entry = cache.setdefault(stage.name, {})
        owned = {out: h for out in outputs(stage, self.io(stage))
                 if not out.startswith("dataset:") and (h := self.hasher.artifact(out))}
        entry["owned"] = {**entry.get("owned", {}), **owned}
        _write_json(self.cache_path, cache)

    def _cache(self) -> dict[str, Any]:
        try:
            return json.loads(self.cache_path.read_text())
        except (OSError, ValueError):
            return {}

    def _reusable(self, stage: Stage, key: str, cache: dict[str, Any]) -> dict[str, str] | None:
        entry = cache.get(stage.name)
        if not entry or entry.get("key") != key or not cacheable(stage, self.io(stage)):
            return None
        now = {out: self.hasher.artifact(out) for out in entry.get("outputs", {})}
        return now if now == entry["outputs"] else None

    # -- run ---------------------------------------------------------------------------------
    def run(self, *, start: str | None = None, only: str | None = None, force: bool = False,
            echo=print, executor: ExecutorSpec | None = None) -> tuple[Path, list[StageResult]]:
        """Run the selected stages; ``executor`` says how many at once and where (default:
        one at a time, in this process). Independent stages (a matrix's cells, stages whose
        inputs are ready) run side by side; a failed stage stops only what depends on it."""
        stages = self.select(start=start, only=only)
        self.replace_any = force
        self.check(stages)
        forced = force or start is not None or only is not None
        spec = executor or ExecutorSpec()
        with command_pool(spec, self.ws) as pool:  # Ray refused (unreachable…) before a run
            return self._run(stages, forced, echo, pool)

    def _run(self, stages: list[Stage], forced: bool, echo,
             pool: CommandPool | None) -> tuple[Path, list[StageResult]]:
        self.home.mkdir(parents=True, exist_ok=True)
        run_dir = self._run_dir()
        (run_dir / "logs").mkdir()
        results = [StageResult(s.name, ["workbench", *s.argv()]) for s in self.recipe.stages]
        by_name = {r.name: r for r in results}
        selected = {s.name for s in stages}
        for r in results:
            if r.name not in selected:
                r.status = "not selected"
        started = datetime.now(timezone.utc)
        record = {"pipeline": self.recipe.name, "recipe": str(self.recipe.path),
                  "id": run_dir.name, "workspace": str(self.ws.root),
                  "started_utc": started.isoformat(timespec="seconds"),
                  "vars": dict(self.recipe.vars), "software": software(), "status": "running",
                  "executor": pool.spec.describe() if pool is not None else "this process"}

        def save(status: str) -> None:
            record["status"] = status
            record["seconds"] = round((datetime.now(timezone.utc) - started).total_seconds(), 3)
            record["stages"] = [r.record() for r in results]
            _write_json(run_dir / "run.json", record)

        save("running")
        status = "succeeded"
        try:
            Schedule(self, stages, by_name, run_dir, forced=forced, echo=echo, save=save,
                     pool=pool).run()
        except KeyboardInterrupt:
            status = "interrupted"
            raise
        except BaseException:  # a failed stage, or the runner itself: never "succeeded"
            status = "failed"
            raise
        finally:
            self._stop_servers(echo)
            for r in results:
                if r.status == "pending":
                    r.status = "not run"
            save(status)
            report = write_report(run_dir, self.recipe, results, record, self.ws)
            echo(f"run {run_dir.name} {status}: {self.ws.relative(run_dir / 'run.json')}, "
                 f"report {self.ws.relative(report)}")
        return run_dir, results

    def _run_dir(self) -> Path:
        stamp = datetime.now(timezone.utc).strftime("%Y%m%d-%H%M%S")
        for n in range(1, 1000):
            path = self.home / (stamp if n == 1 else f"{stamp}-{n}")
            try:
                path.mkdir()
                return path
            except FileExistsError:
                continue
        raise RecipeError(f"cannot make a run folder under {self.home}")

    def _argv(self, stage: Stage, *, force: bool) -> list[str]:
        """The stage's command plus what the runner owns: the workspace, and --force (a stage
        that runs again replaces what it wrote before)."""
        argv = stage.argv()
        if force and self.accepts(stage.verb, "force"):
            argv.append("--force")
        if self.accepts(stage.verb, "workspace"):
            argv += ["--workspace", str(self.ws.root)]
        return argv

    def _serve(self, stage: Stage, result: StageResult, run_dir: Path, echo,
               timeout_s: float = 60.0) -> None:
        """Start a background stage as its own process; ready when ``stage.ready`` exists."""
        log_path = self.log_path(run_dir, stage)
        argv = [sys.executable, "-m", "workbench", *self._argv(stage, force=False)]
        t0 = time.perf_counter()
        with open(log_path, "w") as log:
            proc = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT,
                                    stdin=subprocess.DEVNULL)
        self.servers.append((stage.name, proc))
        ready = self.ws.output(stage.ready) if stage.ready else None
        while ready is not None and not ready.exists():
            if proc.poll() is not None or time.perf_counter() - t0 > timeout_s:
                result.status, result.exit_code = "failed", proc.poll()
                raise StageFailed(f"background stage {stage.name!r} did not come up ({ready} "
                                  f"never appeared); see {self.ws.relative(log_path)}")
            time.sleep(0.05)
        result.status, result.seconds = "serving", time.perf_counter() - t0
        echo(f"    serving in the background (pid {proc.pid}) until the run ends")

    def _stop_servers(self, echo) -> None:
        for name, proc in reversed(self.servers):
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
                try:
                    proc.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
            echo(f"stopped background stage {name}")
        self.servers.clear()

    def log_path(self, run_dir: Path, stage: Stage) -> Path:
        return run_dir / "logs" / f"{stage.name.replace(os.sep, '_')}.log"

    def prepare(self, stage: Stage, result: StageResult, run_dir: Path, *, forced: bool,
                echo) -> bool:
        """Hash the stage's inputs into its key; True if the cache holds its outputs (then
        it is done: ``cached``, its console output replayed)."""
        cache = self._cache()
        result.inputs = self.hasher.stage_inputs(stage, self.io(stage))
        result.key = _key(stage, result.inputs)
        reused = None if forced else self._reusable(stage, result.key, cache)
        if reused is None:
            return False
        result.status, result.outputs = "cached", reused
        result.stdout = cache[stage.name].get("stdout", "")
        self.log_path(run_dir, stage).write_text(result.stdout)
        sys.stdout.write(result.stdout)
        echo(f"    unchanged since run {cache[stage.name].get('run', '?')}: "
             "reused from the cache")
        return True

    def inline(self, stage: Stage, result: StageResult, run_dir: Path) -> int:
        """Run a prepared stage in this process, its output on the console and in its log;
        returns its exit code (KeyboardInterrupt passes, after recording what it left)."""
        # replacing is safe: `check` refused any output in the way that this pipeline did not
        # write, unless `workbench run --force` said to replace it
        argv = self._argv(stage, force=True)
        captured = io.StringIO()
        t0 = time.perf_counter()
        with open(self.log_path(run_dir, stage), "w") as log, \
                contextlib.redirect_stdout(_Tee(sys.stdout, log, captured)), \
                contextlib.redirect_stderr(_Tee(sys.stderr, log)):
            try:
                code = self.execute(argv)
            except SystemExit as exc:  # argparse refusing an option value
                code = exc.code if isinstance(exc.code, int) else 2
            except KeyboardInterrupt:
                result.status, result.seconds = "interrupted", time.perf_counter() - t0
                self._own(stage)
                raise
            except Exception as exc:  # the command crashed instead of refusing cleanly
                print(f"error: {type(exc).__name__}: {exc}", file=sys.stderr)
                code = 1
        result.seconds, result.stdout = time.perf_counter() - t0, captured.getvalue()
        return code

    def finish(self, stage: Stage, result: StageResult, run_dir: Path, code: int) -> str | None:
        """Record a stage that exited with ``code``: what it left is the pipeline's, and on
        success its key and outputs go to the cache. Returns why it failed, or None."""
        self._own(stage)
        result.exit_code = code
        log_path = self.ws.relative(self.log_path(run_dir, stage))
        if code == 130:
            result.status = "interrupted"
            return f"stage {stage.name!r} was interrupted"
        if code not in stage.accept_exit:
            result.status = "failed"
            return (f"stage {stage.name!r} (`workbench {stage.verb}`) failed with exit code "
                    f"{code}; its output is in {log_path}")
        result.outputs = {out: self.hasher.artifact(out) for out in outputs(stage, self.io(stage))}
        lost = [o for o, h in result.outputs.items() if h is None]
        if lost:
            result.status = "failed"
            return f"stage {stage.name!r} exited {code} but did not write {lost[0]!r}"
        result.status = "ran"
        cache = self._cache()  # re-read: nothing else should write it, but never lose entries
        cache[stage.name] = {**cache.get(stage.name, {}), "key": result.key,
                             "outputs": result.outputs, "stdout": result.stdout,
                             "run": run_dir.name}
        _write_json(self.cache_path, cache)
        return None
