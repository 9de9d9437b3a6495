"""Training material: the segments of a dataset split as (input, output) arrays."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from workbench.datasets import DatasetVersion
from workbench.errors import ConfigError


@dataclass
class Records:
    """Contiguous segments, each an input u (n,) and output y (n,) [record units]."""

    inputs: list[np.ndarray]
    outputs: list[np.ndarray]
    rate_hz: float
    at_rest: list[bool]  # the segment starts at a log's rest state (t_ns = 0)

    @classmethod
    def from_split(cls, ds: DatasetVersion, split: str, *, input: str = "command",
                   output: str = "displacement") -> Records:
        for name in (input, output):
            if name not in ds.columns:
                raise ConfigError(f"dataset {ds.id} has no column {name!r} (it has "
                                  f"{', '.join(list(ds.columns)[1:])})")
        us, ys, rest = [], [], []
        for seg in ds.split(split).segments(["t_ns", input, output]):
            us.append(np.ascontiguousarray(seg[input], dtype=np.float64))
            ys.append(np.ascontiguousarray(seg[output], dtype=np.float64))
            rest.append(bool(seg["t_ns"][0] == 0))
        return cls(us, ys, ds.rate_hz, rest)

    @property
    def samples(self) -> int:
        return sum(u.size for u in self.inputs)

    def __bool__(self) -> bool:
        return bool(self.inputs)

    def joined(self) -> tuple[np.ndarray, np.ndarray]:
        return np.concatenate(self.inputs), np.concatenate(self.outputs)

    def require(self, span: int, *, what: str) -> None:
        longest = max((u.size for u in self.inputs), default=0)
        if longest <= span:
            raise ConfigError(f"{what}: the lags need more than {span} samples per segment, but "
                              f"the longest segment has {longest}; use shorter lags or longer "
                              "records")
