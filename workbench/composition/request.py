"""The typed request a controlled run is a pure function of (with its seed).

`trial`, `replay` and `compare` build a `TrialRequest`; `workbench.trials.run_trial` turns it
into a plant, a twin, a tuned controller, a closed loop and a session log. The same request
and seed give the same log, bit for bit (wall-clock timings aside), on any worker.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from workbench.composition.plants import PlantSpec


@dataclass(frozen=True)
class Replayed:
    """A logged trial's reference and rest, replayed: (settling, tracking) references [um],
    the rest (command [V], displacement [um]) and command range [V] of the logged plant (a
    model twin starts there), and what the session records of the original."""

    settle: np.ndarray
    track: np.ndarray
    rest: tuple[float, float]
    command_range: tuple[float, float]
    reference: dict[str, Any]
    of: dict[str, Any]


@dataclass(frozen=True)
class TrialRequest:
    """One controlled run.

    Attributes
    ----------
    plant : PlantSpec
        Which plant (every door: presets, ``py:``, ``gcs:``, ``model:``).
    controller : str
        A name in `workbench.composition.controllers.CONTROLLERS`.
    out : Path
        The session log to write.
    reference : ReferenceSpec or None
        What to track (None when ``replayed`` gives the arrays).
    duration_s : float
        Seconds of tracking [s].
    model : Path, optional
        The identified model the controller predicts with (resolved folder).
    options : dict
        The controller's ``--set`` options (model folders in them resolved).
    settle_s : float
        Settling before the tracking phase [s].
    seed : int, optional
        The simulator's noise seed; the tuner's twin takes seed + 1.
    divergence_um : float, optional
        The divergence bound [um] (default: the reference's span plus the controller's slack).
    replayed : Replayed, optional
        A logged trial's reference instead of ``reference``.
    backend : str
        ``numba`` (the Python runtime) or ``c`` (the controller exported to C, compiled and
        verified before the run: `workbench.export.backend`).
    """

    plant: PlantSpec
    controller: str
    out: Path
    reference: Any = None
    duration_s: float = 2.0
    model: Path | None = None
    options: dict[str, Any] = field(default_factory=dict)
    settle_s: float = 0.2
    seed: int | None = None
    realtime: bool = False
    force: bool = False
    divergence_um: float | None = None
    replayed: Replayed | None = None
    backend: str = "numba"
