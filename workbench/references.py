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
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from workbench.errors import ConfigError
from workbench.excitation import EXCITATIONS, Range, Step, make_excitation, samples_for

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
            raise ConfigError(f"unknown reference {text!r}; choose one of {', '.join(KINDS)} "
                              "or file:PATH.csv")
        if target is not None and text != "step":
            raise ConfigError("--target applies to --reference step only")
        make_excitation(text, **params)  # refuses options the shape does not take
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
                shape = dataclasses.replace(shape, offset_v=start, amplitude_v=spec.target - start)
            elif shape.offset_v is None:
                shape = dataclasses.replace(shape, offset_v=start)
        if reachable is None and (shape.amplitude_v is None or shape.offset_v is None):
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
    return ref


def _from_file(path: Path, rate_hz: float, duration_s: float) -> np.ndarray:
    import polars as pl

    try:
        frame = pl.read_csv(path)
    except (OSError, pl.exceptions.PolarsError) as exc:
        raise ConfigError(f"cannot read the reference file {path}: {exc}") from exc
    if "reference" not in frame.columns:
        raise ConfigError(f"{path}: no column 'reference' (columns: {', '.join(frame.columns)})")
    r = frame["reference"].cast(pl.Float64).to_numpy()
    if not np.all(np.isfinite(r)):
        bad = int(np.flatnonzero(~np.isfinite(r))[0])
        raise ConfigError(f"{path}: row {bad + 2}: reference is not a finite number")
    n = samples_for(rate_hz, duration_s)
    if "t_s" in frame.columns:
        t = frame["t_s"].cast(pl.Float64).to_numpy()
        if np.any(np.diff(t) <= 0):
            raise ConfigError(f"{path}: t_s must increase strictly")
        return np.interp(np.arange(n) / rate_hz, t, r)
    if r.size < n:
        raise ConfigError(f"{path}: {r.size} rows, fewer than the {n} control periods of "
                          f"{duration_s:g} s at {rate_hz:g} Hz; add a t_s column to interpolate")
    return r[:n].copy()


assert set(KINDS) <= set(EXCITATIONS)
