"""References a controller tracks: the excitation shapes in displacement units, or a file.

``--reference sine --frequency 10 --amplitude 4 --offset 4`` is `001_…`'s
4 sin(2πft − π/2) + 4 µm. Amplitude and offset are in the output's unit (µm); left out, they
fill the reachable range (the identified model's training range) as excitations fill a
plant's command range. A step takes ``--target`` (its final value; it starts from the rest
position). ``file:PATH.csv`` reads a column ``reference`` (and ``t_s`` to interpolate at the
control rate; without it, one row per control period).
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from workbench.errors import ConfigError
from workbench.excitation import EXCITATIONS, Range, Step, make_excitation, samples_for
from workbench.signals import MAX_ABS_VALUE

KINDS = ("sine", "triangle", "step", "staircase", "mixed-sines", "multisine", "chirp",
         "sawtooth", "aprbs")


@dataclass(frozen=True)
class ReferenceSpec:
    kind: str  # one of KINDS, or "file"
    params: dict[str, Any] = field(default_factory=dict)  # excitation fields (µm for levels)
    path: Path | None = None
    target: float | None = None  # step: final value

    @classmethod
    def parse(cls, text: str, params: dict[str, Any], target: float | None = None
              ) -> ReferenceSpec:
        if text.startswith("file:"):
            if params:
                raise ConfigError(f"a file reference takes no shape options ({', '.join(params)})")
            return cls("file", {}, Path(text[5:]))
        if text not in KINDS:
            close = difflib.get_close_matches(text, KINDS, n=1)
            hint = f"did you mean {close[0]!r}? " if close else ""
            raise ConfigError(f"unknown reference {text!r}; {hint}choose one of "
                              f"{', '.join(KINDS)} or file:PATH.csv")
        if target is not None and text != "step":
            raise ConfigError("--target applies to --reference step only")
        if target is not None and not (isinstance(target, (int, float))
                                       and math.isfinite(target)):
            raise ConfigError(f"--target must be a finite number, got {target}")
        make_excitation(text, **params).check_finite()  # and options the shape does not take
        return cls(text, dict(params), None, target)

    def describe(self) -> dict[str, Any]:
        return {"kind": self.kind, "params": self.params,
                "path": str(self.path) if self.path else None, "target": self.target}


def render(spec: ReferenceSpec, *, rate_hz: float, duration_s: float, seed: int | None,
           start: float, reachable: Range | None) -> np.ndarray:
    """The reference for every control period of the tracking phase, clipped (with a warning)
    to ``reachable`` when given. ``start`` is the rest position (a step's first level)."""
    if spec.kind == "file":
        ref = _from_file(spec.path, rate_hz, duration_s)
    else:
        shape = make_excitation(spec.kind, **spec.params)
        if isinstance(shape, Step):
            if spec.target is not None:
                shape = dataclasses.replace(shape, offset=start, amplitude=spec.target - start)
            elif shape.offset is None:
                shape = dataclasses.replace(shape, offset=start)
        if reachable is None and (shape.amplitude is None or shape.offset is None):
            raise ConfigError(f"give --amplitude and --offset (um) for the {spec.kind} reference: "
                              "without a model there is no known reachable range to fill")
        shape.validate(rate_hz, duration_s)
        shape = shape.resolved(reachable or Range(-np.inf, np.inf))
        ref = shape.render(rate_hz=rate_hz, duration_s=duration_s, seed=seed)
    if reachable is not None:
        lo, hi = float(ref.min()), float(ref.max())
        if lo < reachable.lo or hi > reachable.hi:
            warnings.warn(f"the reference spans {lo:.4g}…{hi:.4g} um, beyond the reachable "
                          f"{reachable.lo:.4g}…{reachable.hi:.4g} um (the model's training "
                          "range); it is clipped to it", stacklevel=2)
            ref = np.clip(ref, reachable.lo, reachable.hi)
    _check_values(ref, spec)
    return ref


def _check_values(ref: np.ndarray, spec: ReferenceSpec) -> None:
    """Refuse a reference that overflowed (a huge --amplitude plus --offset) or is absurd."""
    bad = np.flatnonzero(~(np.abs(ref) <= MAX_ABS_VALUE))
    if bad.size:
        where = f"{spec.path}: row {bad[0] + 2}" if spec.path else f"the {spec.kind} reference"
        raise ConfigError(f"{where} reaches {ref[bad[0]]:g} um, beyond ±{MAX_ABS_VALUE:g}; give "
                          "a reference in the stage's range")


def _from_file(path: Path, rate_hz: float, duration_s: float) -> np.ndarray:
    import polars as pl

    try:
        frame = pl.read_csv(path)
    except (OSError, pl.exceptions.PolarsError) as exc:
        raise ConfigError(f"cannot read the reference file {path}: {exc}") from exc
    if "reference" not in frame.columns:
        raise ConfigError(f"{path}: no column 'reference' (columns: {', '.join(frame.columns)})")
    r = _numbers(frame, "reference", path)
    n = samples_for(rate_hz, duration_s)
    if r.size == 0:
        raise ConfigError(f"{path}: no rows")
    if "t_s" in frame.columns:
        t = _numbers(frame, "t_s", path)
        back = np.flatnonzero(np.diff(t) <= 0)
        if back.size:
            raise ConfigError(f"{path}: row {back[0] + 3}: t_s must increase strictly "
                              f"({t[back[0]]:g} then {t[back[0] + 1]:g})")
        period = 1.0 / rate_hz  # np.interp would hold the end values without a word
        if t[0] > period or t[-1] < (n - 2) * period:
            raise ConfigError(f"{path}: t_s spans {t[0]:g}…{t[-1]:g} s, but the reference is "
                              f"needed over 0…{(n - 1) / rate_hz:g} s; extend the file or "
                              "shorten --duration")
        return np.interp(np.arange(n) / rate_hz, t, r)
    if r.size < n:
        raise ConfigError(f"{path}: {r.size} rows, fewer than the {n} control periods of "
                          f"{duration_s:g} s at {rate_hz:g} Hz; add a t_s column to interpolate")
    return r[:n].copy()


def _numbers(frame, column: str, path: Path) -> np.ndarray:
    """A column as finite float64, naming the first row (CSV line) that is not."""
    import polars as pl

    try:
        values = frame[column].cast(pl.Float64, strict=False).to_numpy()
    except pl.exceptions.PolarsError as exc:
        raise ConfigError(f"{path}: column {column!r} is not numeric ({exc})") from None
    bad = np.flatnonzero(~(np.abs(values) <= MAX_ABS_VALUE))
    if bad.size:
        raw = frame[column][int(bad[0])]
        raise ConfigError(f"{path}: row {bad[0] + 2}: {column} is {raw!r}, not a finite number "
                          f"within ±{MAX_ABS_VALUE:g}; fix that row")
    return values


assert set(KINDS) <= set(EXCITATIONS)
