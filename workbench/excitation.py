"""Excitation signals: frozen descriptions, rendered purely from (rate, duration, seed).

Every signal is scaled into the plant's command range unless the user fixes its amplitude or
offset; then `Excitation.check` refuses one that would leave the range and says by how much.
Rendering streams: ``source(...).take(n)`` yields consecutive blocks whose concatenation equals
``render(...)``, so an hour-long acquisition never holds its whole input in memory.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from workbench.errors import ConfigError, LimitError

MARGIN = 0.05  # default signals keep 5 % of the range clear at each end
MAX_PERIOD_S = 60.0  # longest multisine period rendered at once (memory bound)
MAX_SAMPLES = 100_000_000  # one session: 0.8 GB per float64 channel (2.8 h at 10 kHz)
MAX_COMPONENTS = 1000  # mixed sines: a block is evaluated as (samples, components)
FLAGS = {"amplitude": "--amplitude", "offset": "--offset", "frequency_hz": "--frequency",
         "phase_deg": "--phase", "band_hz": "--band", "rms": "--rms", "rise": "--rise",
         "delay_s": "--delay", "hold_s": "--hold", "max_hold_s": "--max-hold"}


@dataclass(frozen=True)
class Range:
    lo: float
    hi: float

    @property
    def span(self) -> float:
        return self.hi - self.lo


def samples_for(rate_hz: float, duration_s: float, *, option: str = "--duration") -> int:
    """Samples in ``duration_s`` at ``rate_hz``, refused beyond `MAX_SAMPLES` (one session's
    arrays are allocated whole); ``option`` names the seconds in messages."""
    if not (math.isfinite(duration_s) and duration_s > 0):
        raise ConfigError(f"{option} must be a positive number of seconds, got {duration_s}")
    if not (math.isfinite(rate_hz) and rate_hz > 0):
        raise ConfigError(f"rate must be a positive number of Hz, got {rate_hz}")
    n = round(duration_s * rate_hz)
    if n < 1:
        raise ConfigError(f"{duration_s} s at {rate_hz} Hz is less than one sample")
    if n > MAX_SAMPLES:
        raise ConfigError(f"{option} {duration_s:g} s at {rate_hz:g} Hz is {n:.3g} samples, "
                          f"more than the {MAX_SAMPLES:.0e} one session holds; split it into "
                          "shorter sessions or lower --rate")
    return n


class Source:
    """Sequential renderer: ``take(n)`` returns the next n samples (V, or µm for a reference)."""

    def __init__(self, fn, total: int):
        self._fn, self._pos, self.total = fn, 0, total

    def take(self, n: int) -> np.ndarray:
        n = min(n, self.total - self._pos)
        out = self._fn(self._pos, n)
        self._pos += n
        return out


@dataclass(frozen=True)
class Excitation:
    """Base: ``amplitude`` is the peak deviation from ``offset``; None fills the range.

    Levels are in the unit of the signal the shape drives: V for an acquisition's command,
    µm for a trial's reference (`workbench.references`), so the fields carry no unit suffix.
    """

    kind: ClassVar[str] = ""
    amplitude: float | None = None
    offset: float | None = None

    def resolved(self, limits: Range) -> Excitation:
        """Fill amplitude and offset from the command range where the user left them out."""
        offset = self.offset if self.offset is not None else (limits.lo + limits.hi) / 2
        if self.amplitude is not None:
            amplitude = self.amplitude
        else:
            room = min(offset - limits.lo, limits.hi - offset) - MARGIN * limits.span
            amplitude = max(room, 0.0)
        return dataclasses.replace(self, amplitude=amplitude, offset=offset)

    def bounds(self) -> tuple[float, float]:
        """Exact min and max of the resolved signal, in its unit (V or µm)."""
        return self.offset - self.amplitude, self.offset + self.amplitude

    def check(self, limits: Range, *, plant: str) -> None:
        lo, hi = self.bounds()
        if hi > limits.hi + 1e-9:
            raise LimitError(f"{self.kind} excitation reaches {hi:.4g} V, {hi - limits.hi:.4g} V "
                             f"above {plant}'s limit of {limits.hi:g} V; lower --amplitude "
                             "or --offset")
        if lo < limits.lo - 1e-9:
            raise LimitError(f"{self.kind} excitation reaches {lo:.4g} V, {limits.lo - lo:.4g} V "
                             f"below {plant}'s limit of {limits.lo:g} V; lower --amplitude "
                             "or raise --offset")

    def check_finite(self) -> None:
        """Refuse a NaN or infinite parameter, naming its option: no bound check catches
        one (every comparison with NaN is false)."""
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            for v in value if isinstance(value, tuple) else (value,):
                if isinstance(v, float) and not math.isfinite(v):
                    raise ConfigError(f"{FLAGS.get(f.name, f.name)} must be a finite number, "
                                      f"got {v}")

    def validate(self, rate_hz: float, duration_s: float) -> None:
        self.check_finite()
        if self.amplitude is not None and self.amplitude < 0:
            raise ConfigError(f"--amplitude must be ≥ 0, got {self.amplitude}")

    def source(self, *, rate_hz: float, duration_s: float, seed: int | None) -> Source:
        raise NotImplementedError

    def render(self, *, rate_hz: float, duration_s: float, seed: int | None = None) -> np.ndarray:
        src = self.source(rate_hz=rate_hz, duration_s=duration_s, seed=seed)
        return src.take(src.total)

    def describe(self) -> dict[str, Any]:
        return {"kind": self.kind, **dataclasses.asdict(self)}


def _times(rate_hz: float):
    return lambda start, n: (start + np.arange(n, dtype=np.float64)) / rate_hz


def _check_frequency(f: float, rate_hz: float, name: str = "--frequency") -> None:
    if not (math.isfinite(f) and f > 0):
        raise ConfigError(f"{name} must be a positive number of Hz, got {f}")
    if f >= rate_hz / 2:
        raise ConfigError(f"{name} {f:g} Hz is at or above the Nyquist frequency "
                          f"{rate_hz / 2:g} Hz of --rate {rate_hz:g}")


@dataclass(frozen=True)
class Sine(Excitation):
    kind: ClassVar[str] = "sine"
    frequency_hz: float = 1.0
    phase_deg: float = -90.0  # −90° starts at the minimum, as 001_…'s 40 sin(2πt − π/2) + 50

    def validate(self, rate_hz, duration_s):
        super().validate(rate_hz, duration_s)
        _check_frequency(self.frequency_hz, rate_hz)

    def source(self, *, rate_hz, duration_s, seed):
        t, w, ph = _times(rate_hz), 2 * math.pi * self.frequency_hz, math.radians(self.phase_deg)
        a, o = self.amplitude, self.offset
        return Source(lambda s, n: o + a * np.sin(w * t(s, n) + ph), samples_for(rate_hz, duration_s))


@dataclass(frozen=True)
class Triangle(Excitation):
    kind: ClassVar[str] = "triangle"
    frequency_hz: float = 1.0

    def validate(self, rate_hz, duration_s):
        super().validate(rate_hz, duration_s)
        _check_frequency(self.frequency_hz, rate_hz)

    def source(self, *, rate_hz, duration_s, seed):
        t, f, a, o = _times(rate_hz), self.frequency_hz, self.amplitude, self.offset

        def fn(s, n):
            phase = (t(s, n) * f) % 1.0  # starts at the minimum
            return o + a * (1.0 - 4.0 * np.abs(phase - 0.5))
        return Source(fn, samples_for(rate_hz, duration_s))


@dataclass(frozen=True)
class Sawtooth(Excitation):
    """Slow rise over ``rise`` of each period, then back down: the stick–slip drive."""

    kind: ClassVar[str] = "sawtooth"
    frequency_hz: float = 5.0
    rise: float = 1.0  # fraction of the period spent rising; 1.0 drops in one sample

    def validate(self, rate_hz, duration_s):
        super().validate(rate_hz, duration_s)
        _check_frequency(self.frequency_hz, rate_hz)
        if not 0.5 <= self.rise <= 1.0:
            raise ConfigError(f"--rise must be in [0.5, 1], got {self.rise}")

    def source(self, *, rate_hz, duration_s, seed):
        t, f, a, o, r = _times(rate_hz), self.frequency_hz, self.amplitude, self.offset, self.rise

        def fn(s, n):
            phase = (t(s, n) * f) % 1.0
            up = phase / r
            down = 1.0 - (phase - r) / max(1.0 - r, 1e-12)
            return o + a * (2.0 * np.where(phase < r, up, down) - 1.0)
        return Source(fn, samples_for(rate_hz, duration_s))


@dataclass(frozen=True)
class Chirp(Excitation):
    """Sine sweep from band_hz[0] to band_hz[1] over the duration, starting at the minimum."""

    kind: ClassVar[str] = "chirp"
    band_hz: tuple[float, float] = (1.0, 100.0)
    sweep: str = "log"

    def validate(self, rate_hz, duration_s):
        super().validate(rate_hz, duration_s)
        _check_band(self.band_hz, rate_hz)
        if self.sweep not in ("linear", "log"):
            raise ConfigError(f"--sweep must be linear or log, got {self.sweep!r}")

    def source(self, *, rate_hz, duration_s, seed):
        f0, f1 = self.band_hz
        total = samples_for(rate_hz, duration_s)
        T, t, a, o = total / rate_hz, _times(rate_hz), self.amplitude, self.offset
        if self.sweep == "linear":
            phase = lambda x: 2 * math.pi * (f0 * x + (f1 - f0) * x**2 / (2 * T))
        else:
            k = math.log(f1 / f0) / T
            phase = lambda x: 2 * math.pi * f0 * np.expm1(k * x) / k
        return Source(lambda s, n: o - a * np.cos(phase(t(s, n))), total)


def _check_band(band: tuple[float, float], rate_hz: float) -> None:
    lo, hi = band
    if not (0 < lo < hi):
        raise ConfigError(f"--band {lo:g}:{hi:g} must satisfy 0 < LO < HI")
    _check_frequency(hi, rate_hz, "--band upper edge")


@dataclass(frozen=True)
class Multisine(Excitation):
    """Random-phase multisine: flat amplitude spectrum over ``band_hz``, ``periods`` identical
    periods in the duration; scaled to ``rms`` if given, else to its peak ``amplitude``."""

    kind: ClassVar[str] = "multisine"
    band_hz: tuple[float, float] = (1.0, 100.0)
    rms: float | None = None
    periods: int | None = None  # None: as few as keep each period ≤ 60 s

    def resolved(self, limits):
        if self.rms is not None and self.amplitude is None:
            offset = self.offset if self.offset is not None else (limits.lo + limits.hi) / 2
            return dataclasses.replace(self, offset=offset)
        return super().resolved(limits)

    def validate(self, rate_hz, duration_s):
        super().validate(rate_hz, duration_s)
        _check_band(self.band_hz, rate_hz)
        if self.periods is not None and self.periods < 1:
            raise ConfigError(f"--periods must be ≥ 1, got {self.periods}")
        if self.rms is not None and self.amplitude is not None:
            raise ConfigError("give --rms or --amplitude for a multisine, not both")
        if not self._lines(rate_hz, duration_s)[1].size:
            raise ConfigError(f"--band {self.band_hz[0]:g}:{self.band_hz[1]:g} Hz holds no "
                              f"frequency line at this period's resolution; lengthen "
                              "--duration or use fewer --periods")

    def _lines(self, rate_hz, duration_s) -> tuple[int, np.ndarray]:
        total = samples_for(rate_hz, duration_s)
        periods = self.periods or max(1, math.ceil(duration_s / MAX_PERIOD_S))
        n_period = max(2, total // periods)
        freqs = np.fft.rfftfreq(n_period, 1.0 / rate_hz)
        lines = np.flatnonzero((freqs >= self.band_hz[0]) & (freqs <= self.band_hz[1]))
        return n_period, lines

    def one_period(self, rate_hz, duration_s, seed) -> np.ndarray:
        """One period, zero mean, unit peak (or unit RMS when ``rms`` is set)."""
        n_period, lines = self._lines(rate_hz, duration_s)
        phases = np.random.default_rng(seed).uniform(0, 2 * np.pi, lines.size)
        spectrum = np.zeros(n_period // 2 + 1, dtype=complex)
        spectrum[lines] = np.exp(1j * phases)
        x = np.fft.irfft(spectrum, n_period)
        scale = np.sqrt(np.mean(x**2)) if self.rms is not None else np.max(np.abs(x))
        return x / scale

    def bounds_for(self, rate_hz, duration_s, seed) -> tuple[float, float]:
        x = self.one_period(rate_hz, duration_s, seed) * self._gain()
        return self.offset + float(x.min()), self.offset + float(x.max())

    def _gain(self) -> float:
        return self.rms if self.rms is not None else self.amplitude

    def source(self, *, rate_hz, duration_s, seed):
        x = self.offset + self._gain() * self.one_period(rate_hz, duration_s, seed)
        return Source(lambda s, n: x[(s + np.arange(n)) % x.size], samples_for(rate_hz, duration_s))


@dataclass(frozen=True)
class Step(Excitation):
    """Hold ``offset`` for ``delay_s`` (default: a tenth of the duration), then step by
    ``amplitude`` (may be negative)."""

    kind: ClassVar[str] = "step"
    delay_s: float | None = None

    def resolved(self, limits):
        offset = self.offset if self.offset is not None else limits.lo + MARGIN * limits.span
        amplitude = (self.amplitude if self.amplitude is not None
                     else limits.hi - MARGIN * limits.span - offset)
        return dataclasses.replace(self, amplitude=amplitude, offset=offset)

    def bounds(self):
        return min(self.offset, self.offset + self.amplitude), max(
            self.offset, self.offset + self.amplitude)

    def validate(self, rate_hz, duration_s):
        self.check_finite()  # the amplitude of a step may be negative
        if self.delay_s is not None and not 0 <= self.delay_s < duration_s:
            raise ConfigError(f"--delay must be in [0, duration) s, got {self.delay_s}")

    def source(self, *, rate_hz, duration_s, seed):
        delay = self.delay_s if self.delay_s is not None else duration_s / 10
        k0, a, o = round(delay * rate_hz), self.amplitude, self.offset
        return Source(lambda s, n: o + a * ((s + np.arange(n)) >= k0),
                      samples_for(rate_hz, duration_s))


@dataclass(frozen=True)
class Staircase(Excitation):
    """``levels`` equal steps from the minimum to the maximum and back, each held equally."""

    kind: ClassVar[str] = "staircase"
    levels: int = 5

    def validate(self, rate_hz, duration_s):
        super().validate(rate_hz, duration_s)
        if self.levels < 2:
            raise ConfigError(f"--levels must be ≥ 2, got {self.levels}")
        if 2 * self.levels - 1 > samples_for(rate_hz, duration_s):
            raise ConfigError(f"--levels {self.levels}: {2 * self.levels - 1} steps up and down "
                              f"do not fit in {duration_s:g} s at {rate_hz:g} Hz; use fewer")

    def source(self, *, rate_hz, duration_s, seed):
        total = samples_for(rate_hz, duration_s)
        up = np.linspace(-1.0, 1.0, self.levels)
        steps = np.concatenate([up, up[-2::-1]])
        hold = total / steps.size
        a, o = self.amplitude, self.offset
        return Source(lambda s, n: o + a * steps[np.minimum(((s + np.arange(n)) / hold).astype(
            np.int64), steps.size - 1)], total)


@dataclass(frozen=True)
class APRBS(Excitation):
    """Amplitude-modulated PRBS: uniform random levels held for random times in
    [hold_s, max_hold_s]."""

    kind: ClassVar[str] = "aprbs"
    hold_s: float = 0.005
    max_hold_s: float = 0.05

    def validate(self, rate_hz, duration_s):
        super().validate(rate_hz, duration_s)
        if not 0 < self.hold_s <= self.max_hold_s:
            raise ConfigError(f"need 0 < --hold ({self.hold_s}) ≤ --max-hold ({self.max_hold_s})")
        if self.hold_s * rate_hz < 1:
            raise ConfigError(f"--hold {self.hold_s} s is shorter than one sample at {rate_hz:g} Hz")

    def source(self, *, rate_hz, duration_s, seed):
        rng = np.random.default_rng(seed)
        lo_k = max(1, round(self.hold_s * rate_hz))
        hi_k = max(lo_k, round(self.max_hold_s * rate_hz))
        a, o = self.amplitude, self.offset
        state = {"level": 0.0, "left": 0}

        def fn(s, n):
            out = np.empty(n)
            i = 0
            while i < n:
                if state["left"] == 0:
                    state["level"] = o + a * rng.uniform(-1.0, 1.0)
                    state["left"] = int(rng.integers(lo_k, hi_k + 1))
                m = min(state["left"], n - i)
                out[i:i + m] = state["level"]
                state["left"] -= m
                i += m
            return out
        return Source(fn, samples_for(rate_hz, duration_s))


@dataclass(frozen=True)
class MixedSines(Excitation):
    """Sum of ``components`` sines with random frequencies in ``band_hz``, random amplitudes
    (summing to ``amplitude``) and random phases: the test signal of 000_… (0.5–5 Hz)."""

    kind: ClassVar[str] = "mixed-sines"
    band_hz: tuple[float, float] = (0.5, 5.0)
    components: int = 5

    def validate(self, rate_hz, duration_s):
        super().validate(rate_hz, duration_s)
        _check_band(self.band_hz, rate_hz)
        if not 1 <= self.components <= MAX_COMPONENTS:
            raise ConfigError(f"--components must be in 1…{MAX_COMPONENTS}, got "
                              f"{self.components}")

    def source(self, *, rate_hz, duration_s, seed):
        rng = np.random.default_rng(seed)
        f = rng.uniform(*self.band_hz, self.components)
        w = rng.uniform(0.2, 1.0, self.components)
        amps = self.amplitude * w / w.sum()
        ph = rng.uniform(0, 2 * np.pi, self.components)
        t, o = _times(rate_hz), self.offset

        def fn(s, n):
            tt = t(s, n)[:, None]
            return o + (amps * np.sin(2 * np.pi * f * tt + ph)).sum(axis=1)
        return Source(fn, samples_for(rate_hz, duration_s))


DITHER_STREAM = 0xD1  # the dither's random stream, apart from the signal's own (same seed)


@dataclass(frozen=True)
class Dithered(Excitation):
    """``base`` plus an independent random offset, uniform in ±``dither`` (V), on every sample.

    A smooth signal never moves the stage in alternating steps from one period to the next, and
    a model identified on it only extrapolates there; a predictive controller that then
    produces such steps can be led into a period-2 oscillation it cannot see
    (docs/control.md, the multi-step NMPC on two foreign stages). A dither puts that motion in
    the record. A signal whose amplitude fills the range by default is scaled to leave the
    dither room."""

    kind: ClassVar[str] = "dithered"
    base: Excitation | None = None
    dither: float = 0.0

    def validate(self, rate_hz, duration_s):
        self.base.validate(rate_hz, duration_s)
        if not (math.isfinite(self.dither) and self.dither > 0):
            raise ConfigError(f"--dither must be a positive number of V, got {self.dither}")

    def resolved(self, limits):
        room = Range(limits.lo + self.dither, limits.hi - self.dither)
        if not room.span > 0:
            raise ConfigError(f"--dither {self.dither:g} V leaves no room in the "
                              f"{limits.lo:g}…{limits.hi:g} V command range; use a dither of "
                              "a few % of it")
        return dataclasses.replace(self, base=self.base.resolved(room))

    def bounds(self):
        lo, hi = self.base.bounds()
        return lo - self.dither, hi + self.dither

    def source(self, *, rate_hz, duration_s, seed):
        signal = self.base.source(rate_hz=rate_hz, duration_s=duration_s, seed=seed)
        rng = np.random.default_rng(None if seed is None else [DITHER_STREAM, seed])
        d = self.dither

        def fn(s, n):  # blocks are taken in order, so the stream splits like one call
            return signal.take(n) + rng.uniform(-d, d, n)
        return Source(fn, signal.total)

    def describe(self) -> dict[str, Any]:
        return {**self.base.describe(), "dither": self.dither}


EXCITATIONS: dict[str, type[Excitation]] = {
    cls.kind: cls for cls in (Sine, Multisine, Chirp, Triangle, Sawtooth, Step, Staircase, APRBS,
                              MixedSines)
}


def make_excitation(kind: str, **params: Any) -> Excitation:
    """Build an excitation from the table; refuse parameters that kind does not take."""
    cls = EXCITATIONS.get(kind)
    if cls is None:
        raise ConfigError(f"unknown excitation {kind!r}; choose one of {', '.join(EXCITATIONS)}")
    fields = {f.name for f in dataclasses.fields(cls)}
    extra = sorted(set(params) - fields)
    if extra:
        raise ConfigError(f"{kind} excitation does not take {', '.join(extra)}; "
                          f"it takes {', '.join(sorted(fields))}")
    return cls(**params)


def prepare(excitation: Excitation, *, limits: Range, rate_hz: float, duration_s: float,
            seed: int | None, plant: str) -> Excitation:
    """Validate, scale into ``limits`` and check the result stays inside them."""
    excitation.validate(rate_hz, duration_s)
    resolved = excitation.resolved(limits)
    signal, dither = ((resolved.base, resolved.dither) if isinstance(resolved, Dithered)
                      else (resolved, 0.0))
    if isinstance(signal, Multisine) and signal.rms is not None:
        lo, hi = signal.bounds_for(rate_hz, duration_s, seed)
        lo, hi = lo - dither, hi + dither
        if hi > limits.hi + 1e-9 or lo < limits.lo - 1e-9:
            over = max(hi - limits.hi, limits.lo - lo)
            with_dither = f" and --dither {dither:g} V" if dither else ""
            raise LimitError(f"multisine with --rms {signal.rms:g} V{with_dither} peaks at "
                             f"{lo:.4g}…{hi:.4g} V, {over:.4g} V outside {plant}'s "
                             f"{limits.lo:g}…{limits.hi:g} V; lower --rms or move --offset")
    else:
        resolved.check(limits, plant=plant)
    return resolved
