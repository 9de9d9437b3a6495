"""The closed loop under every controlled run: trials, replay and the tuners.

Each period k the controller gets the reference preview r(k…) and the latest measurement
y(k−1) of the channel it tracks and returns u(k); a safety clamp (the plant's range and slew
limit, finite values only) is applied independently of the controller; the plant holds u(k)
for one period and returns y(k). The loop knows only the `Plant` and `Controller` protocols.

Nothing is lost on a bad ending: Ctrl-C, SIGTERM, a controller exception or the divergence
detector (the tracking error beyond a bound for a sustained time, its envelope growing window
after window — an oscillation building up long before it reaches the bound — or a non-finite
value) ramp the command to the plant's rest value within its slew limit, log that ramp, and end the
run with its status (``interrupted``, ``failed``, ``diverged``).

The module also holds what acquisitions and trials share about a session's timeline: the block
size of a log, the raised-cosine settling ramp and the phase spans.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from workbench.control.base import Controller, Limits
from workbench.pacing import LoopTimer
from workbench.signals import DISPLACEMENT, REFERENCE, T_NS, Channel, Role

BLOCK_S = 0.1  # simulated time per block (and per log message)
REALTIME_BLOCK_S = 0.01  # finer blocks when paced against the wall clock
SAFE_RAMP_S = 0.01  # a safe stop brings the command to rest over at least this long
RAMP_S = 0.05  # a trial's settling: raised-cosine ramp of the reference to its first value
COMPUTE = Channel("ctl.compute_us", "us", Role.STATE, "wall-clock time of the controller's step")


def block_samples(rate_hz: float, *, paced: bool) -> int:
    """Samples per logged block: 0.1 s of simulated time, 10 ms when paced by the clock."""
    return max(1, round((REALTIME_BLOCK_S if paced else BLOCK_S) * rate_hz))


def raised_cosine(start: float, end: float, total: int, ramp_n: int) -> np.ndarray:
    """``total`` samples: a raised-cosine ramp from ``start`` to ``end`` over the first
    ``ramp_n`` (start excluded), then ``end`` held. Shape: (total,)."""
    ramp = start + (end - start) * (1 - np.cos(np.pi * np.arange(1, ramp_n + 1)
                                               / max(ramp_n, 1))) / 2
    return np.concatenate([ramp, np.full(total - ramp_n, end)])


def settling(rest_y: float, first: float, settle_s: float, rate_hz: float) -> np.ndarray:
    """A trial's settling reference [um]: a raised-cosine ramp from rest to the first value of
    the tracking phase, then a hold."""
    total = round(settle_s * rate_hz)
    return raised_cosine(rest_y, first, total, min(round(RAMP_S * rate_hz), total))


def phase_spans(period_ns: int, n_settle: int, n_main: int, main: str) -> dict[str, list[int]]:
    """First and last ``t_ns`` of each phase of a session: the rest sample, ``n_settle``
    samples of settling, ``n_main`` of the phase named ``main`` (``excitation``,
    ``tracking``)."""
    return {"rest": [0, 0], "settle": [period_ns, n_settle * period_ns] if n_settle else [],
            main: [(n_settle + 1) * period_ns, (n_settle + n_main) * period_ns]}


class Diverged(Exception):
    """The divergence detector stopped the loop."""


@dataclass(frozen=True)
class Divergence:
    """Stop when |r − y| > ``bound`` [um] for ``samples`` periods in a row, or on NaN/inf; and,
    with ``window`` > 0, on an oscillation of the error e = r − y: its envelope (half its
    peak-to-peak over a window of ``window`` samples) above ``floor_um`` and either grown past
    ``growth``^``windows`` × its least over the `HISTORY` windows before, or swinging — e
    crossing the band around the last window's middle, from one side to the other, three
    times or more — for ``windows`` windows in a row. An error that merely grows does not
    swing; a limit cycle the command range bounds swings without ever tripping the span
    bound (a rail-to-rail cycle crosses it for a sample or two at a time)."""

    bound: float
    samples: int
    window: int = 0
    growth: float = 1.5
    windows: int = 3
    floor_um: float = math.inf

    def with_envelope(self, *, rate_hz: float, floor_um: float, window_s: float = 0.004,
                      growth: float = 1.5, windows: int = 3) -> Divergence:
        """This detector plus the envelope's: windows of ``window_s`` (at least 16 samples)."""
        return Divergence(self.bound, self.samples, max(16, round(window_s * rate_hz)), growth,
                          windows, floor_um)

    @classmethod
    def for_reference(cls, ref: np.ndarray, rate_hz: float, bound: float | None = None, *,
                      slack_um: float = 1.0) -> Divergence:
        """Default bound: the reference's span plus ``slack_um`` (a controller's own
        ``divergence_slack_um``: a stick–slip stage drags its end-effector a stroke back);
        sustained for 5 ms."""
        span = float(np.ptp(ref)) if ref.size else 0.0
        return cls(bound if bound is not None else span + slack_um,
                   max(1, round(0.005 * rate_hz)))


HISTORY = 20  # windows of envelope the growth is measured against
SWINGS = 3  # band crossings in a window that make it an oscillating one


class _Envelope:
    """The envelope half of `Divergence`, sample by sample: a few comparisons per period."""

    def __init__(self, d: Divergence):
        self.on = d.window > 0
        self.d, self.n, self.hi, self.lo = d, 0, -math.inf, math.inf
        self.ratio = d.growth ** d.windows
        self.past: deque[float] = deque(maxlen=HISTORY)
        self.mid, self.half, self.side, self.swings, self.swinging = 0.0, math.inf, 0, 0, 0

    def add(self, e: float, t_ns: int) -> None:
        self.hi, self.lo = max(self.hi, e), min(self.lo, e)
        side = 1 if e > self.mid + self.half else -1 if e < self.mid - self.half else 0
        if side and side != self.side:
            self.swings += self.side != 0
            self.side = side
        self.n += 1
        if self.n < self.d.window:
            return
        env = (self.hi - self.lo) / 2
        base = min(self.past) if self.past else math.inf
        big = env > self.d.floor_um
        self.swinging = self.swinging + 1 if big and self.swings >= SWINGS else 0
        # a grown envelope must swing too: a reference step (an error that jumps, then
        # overshoots once) is not an oscillation, however small the envelope before it
        grown = big and env > self.ratio * base and self.swings >= SWINGS
        self.past.append(env)
        self.mid, self.half = (self.hi + self.lo) / 2, env / 2
        self.n, self.hi, self.lo, self.swings, self.side = 0, -math.inf, math.inf, 0, 0
        if grown or self.swinging >= self.d.windows:
            how = (f"{env / base:.3g}× its least over the {len(self.past) - 1} windows before"
                   if grown else f"swinging for {self.swinging} windows")
            raise Diverged(f"the error oscillates: its envelope reached {env:.4g} um, {how} "
                           f"({self.d.window}-sample windows, at t = {t_ns / 1e9:.4f} s)")


@dataclass
class LoopResult:
    """What a closed loop returns: the columns of every sample (when kept), how it ended,
    and the deadline overruns of a paced loop."""

    columns: dict[str, np.ndarray]
    status: str = "completed"
    reason: str = ""
    overruns: int = 0


def closed_loop(plant, controller: Controller, reference: np.ndarray, *, seed: int | None,
                divergence: Divergence | None = None, on_block: Callable | None = None,
                realtime: bool = False, keep: bool = True) -> LoopResult:
    """Run ``controller`` on ``plant`` for every value of ``reference`` (r(1), r(2), …).

    Parameters
    ----------
    plant : Plant
        Reset with ``seed``, then stepped once per reference sample.
    controller : Controller
        Reset at the plant's rest sample.
    reference : ndarray, shape (n,)
        The tracked channel's target at each coming sample [um].
    divergence : Divergence, optional
        The detector; None runs to the end whatever happens.
    on_block : callable, optional
        ``on_block(columns_of_block)`` per block (logging, progress).
    realtime : bool
        Pace the loop at the plant's period against the wall clock.
    keep : bool
        Accumulate the columns (False for long logged trials).

    Returns
    -------
    LoopResult
        Columns of every sample including the rest sample at t = 0 (whose reference is the
        rest measurement), and the status.
    """
    run = _Run(plant, controller, reference, realtime=realtime, on_block=on_block, keep=keep)
    rest = plant.reset(seed)
    y = run.start(rest)
    limits, result = run.limits, LoopResult({})
    tracked, observes, step = controller.tracks, controller.observes, controller.step
    padded, preview, buf, row = run.padded, run.preview, run.buf, run.row
    u_prev, above = rest.command_v, 0
    envelope = _Envelope(divergence) if divergence is not None else None
    timer = LoopTimer(plant.info.period_ns) if realtime else None
    try:
        for k in range(reference.size):
            t0 = time.perf_counter()
            u = step(reference=padded[k:k + preview], measurement=y)
            dt_us = (time.perf_counter() - t0) * 1e6
            if not math.isfinite(u):
                raise Diverged(f"the controller returned {u} at sample {k + 1}")
            s = plant.step(limits.clamp(u, u_prev))
            y = s.displacement_um if tracked == DISPLACEMENT.name else s.states[tracked]
            u_prev = s.command_v
            if observes:
                controller.observe(s)
            buf.append(row(s, reference[k], dt_us))
            if divergence is not None:
                above = above + 1 if not abs(reference[k] - y) <= divergence.bound else 0
                if above >= divergence.samples:
                    raise Diverged(f"|r − y| stayed above {divergence.bound:.4g} um for "
                                   f"{divergence.samples} samples (at t = {s.t_ns / 1e9:.4f} s)")
                if envelope.on:
                    envelope.add(reference[k] - y, s.t_ns)
            if len(buf) >= run.block_n:
                buf = run.flush()
            if timer is not None and timer.wait():
                result.overruns += 1
    except Diverged as exc:
        result.status, result.reason = "diverged", str(exc)
    except KeyboardInterrupt:
        result.status, result.reason = "interrupted", "Ctrl-C or SIGTERM"
    except Exception as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        result.status, result.reason = "failed", f"{type(exc).__name__}: {first}"
    if result.status != "completed":
        try:
            _safe_stop(plant, limits, u_prev, buf, row)
        except Exception as exc:  # the plant itself is gone (a rig unplugged): log what we have
            result.reason += f"; no safe stop possible: {type(exc).__name__}: {exc}"
    run.flush()
    result.columns = run.columns()
    return result


class _Run:
    """A loop's bookkeeping: the padded reference, the row builder, the blocks."""

    def __init__(self, plant, controller, reference, *, realtime, on_block, keep):
        info = plant.info
        self.plant, self.controller, self.on_block, self.keep = plant, controller, on_block, keep
        self.limits = Limits.of(info)
        self.preview = max(1, int(controller.preview))
        n = reference.size
        self.padded = np.concatenate([reference, np.full(self.preview,
                                                         reference[-1] if n else 0.0)])
        self.names = [c.name for c in info.all_channels()] + [REFERENCE.name] + \
            [c.name for c in controller.channels] + [COMPUTE.name]
        self.row = _Row(info, controller)
        self.block_n = block_samples(info.rate_hz, paced=realtime)
        self.blocks: list[dict[str, np.ndarray]] = []
        self.buf: list[tuple] = []

    def start(self, rest) -> float:
        """Reset the controller at the rest sample; return the tracked channel's value."""
        c = self.controller
        y = rest.displacement_um if c.tracks == DISPLACEMENT.name else rest.states[c.tracks]
        if c.observes:
            c.observe(rest)
        c.reset(measurement=y, command=rest.command_v)
        self.buf.append(self.row(rest, y, 0.0))
        return y

    def flush(self) -> list[tuple]:
        """Hand the rows so far to ``on_block`` as one columnar block; a fresh row list."""
        if self.buf:
            values = np.array(self.buf, dtype=np.float64)
            block = {name: values[:, i] for i, name in enumerate(self.names)}
            block[T_NS.name] = np.array([r[0] for r in self.buf], dtype=np.int64)  # exact ns
            if self.on_block is not None:
                self.on_block(block)
            if self.keep:
                self.blocks.append(block)
            self.buf = []
        return self.buf

    def columns(self) -> dict[str, np.ndarray]:
        if not (self.keep and self.blocks):
            return {}
        return {key: np.concatenate([b[key] for b in self.blocks]) for key in self.names}


class _Row:
    """One sample as a tuple in the log's column order (a dict per sample costs 20 % of a
    fast loop): the plant's channels, the reference, the controller's internals, its time."""

    def __init__(self, info, controller):
        self.states = [c.name for c in info.channels]
        self.keys = [c.name[4:] for c in controller.channels]
        self.internals = controller.internals
        self.zeros = [0.0] * max(len(self.states), len(self.keys))  # `get`'s defaults

    def __call__(self, sample, reference, dt_us) -> tuple:
        it, zeros = self.internals, self.zeros
        return (sample.t_ns, sample.command_v, sample.displacement_um,
                *map(sample.states.get, self.states, zeros), float(reference),
                *map(it.get, self.keys, zeros), dt_us)


def _safe_stop(plant, limits: Limits, u: float, buf: list, row: _Row) -> None:
    """Bring the command to the rest value within the slew limit, logging every sample."""
    info = plant.info
    n = max(round(SAFE_RAMP_S * info.rate_hz), 1)
    target, last = info.rest_v, u
    for i in range(1, n + 1):
        want = u + (target - u) * (1 - math.cos(math.pi * i / n)) / 2
        step = plant.step(limits.clamp(want, last))
        buf.append(row(step, math.nan, 0.0))
        last = step.command_v
    while abs(last - target) > 1e-9:  # slew-limited: keep going
        step = plant.step(limits.clamp(target, last))
        buf.append(row(step, math.nan, 0.0))
        last = step.command_v
