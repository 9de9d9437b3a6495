"""``trial --backend c``: a controller whose step runs the exported C, compiled now.

`c_controller` takes a controller the workbench has built (its model, config, limits and
filtered-state settings) and returns its C twin with the same `Controller` protocol — name,
preview, channels, internals, describe — so the trial's loop, log and metrics are the same.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from workbench.control.base import ControllerBase
from workbench.export.binding import build
from workbench.export.cgen import controller_sources
from workbench.export.folder import write_files


class CController(ControllerBase):
    """The C twin of ``twin``: `reset` and `step` call the compiled unit; the internals are
    read back after every step in the twin's channel order."""

    def __init__(self, twin, binding, generated):
        self.twin = twin
        self.name = twin.name
        self.preview = twin.preview
        self.tracks, self.divergence_slack_um = twin.tracks, twin.divergence_slack_um
        self.oscillation_check = twin.oscillation_check
        self.channels = twin.channels
        self.limits = twin.limits
        aim = getattr(twin, "aim", None)  # `workbench.control.aim.StageAim`, in Python
        self._aim = aim if aim is not None and aim.active else None
        self.internals = {c.name[4:]: 0.0 for c in self.channels}
        self._keys = list(self.internals)
        self._gen, self._binding = generated, binding
        ffi, lib, top = binding.ffi, binding.lib, binding.top
        self._c = ffi.new(f"wb_{top} *")
        self._reset = getattr(lib, f"wb_{top}_reset")
        self._step = getattr(lib, f"wb_{top}_step")
        self._read = getattr(lib, f"wb_{top}_internals")
        self._ref = np.zeros(self.preview, dtype=binding.dtype)
        self._out = np.zeros(max(generated.n_internals, 1), dtype=binding.dtype)
        self._ref_p = ffi.cast("wb_real *", ffi.from_buffer(self._ref))
        self._out_p = ffi.cast("wb_real *", ffi.from_buffer(self._out))

    def reset(self, *, measurement: float, command: float) -> None:
        self._reset(self._c, measurement, command)
        if self._aim is not None:
            self._aim.reset(measurement)

    def step(self, *, reference, measurement: float) -> float:
        if self._aim is not None:  # aim the stage, as the twin does around its kernel
            reference = self._aim.shift(np.asarray(reference[:self.preview], dtype=np.float64))
        self._ref[:] = reference[:self.preview]
        u = self._step(self._c, self._ref_p, measurement)
        self._read(self._c, self._out_p)
        self.internals.update(zip(self._keys, self._out.tolist()))
        return u

    def describe(self) -> dict:
        return {**self.twin.describe(), "backend": "c", "precision": self._gen.precision,
                "sources_sha256": self._gen.digest(), "compiler": self._binding.compiler}


def c_controller(controller, *, precision: str = "double") -> CController:
    """The C twin of an already-built numba controller (nmpc, dlmpc or pid), generated and
    compiled with the system C compiler now (about a second); refuses a controller without
    a C form, and says which compiler is missing."""
    gen = controller_sources(controller, precision=precision,
                             source="the trial's controller (trial --backend c)")
    with tempfile.TemporaryDirectory(prefix="wb-backend-c-") as tmp:
        write_files(Path(tmp), gen.files)
        binding = build(gen, Path(tmp), instead="or run the trial with --backend numba")
    return CController(controller, binding, gen)
