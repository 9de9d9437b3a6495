"""The conformance check every plant passes: simulators, serial rigs and user plugins.

`check_protocol` is the cheap structural part run when a plugin loads; `check_conformance`
exercises a plant and returns the problems it found (empty when it conforms). The test suite
runs the latter against every preset, the documented plugin example and the rigs.
"""

from __future__ import annotations

import math

import numpy as np

from workbench.errors import ProtocolError
from workbench.plants.protocol import PlantInfo, Sample
from workbench.signals import COMMAND, DISPLACEMENT, T_NS

REQUIRED = ("reset", "step", "simulate", "close")


def check_protocol(plant: object, *, what: str) -> None:
    """Raise `ProtocolError` naming the first thing ``plant`` lacks."""
    for name in REQUIRED:
        if not callable(getattr(plant, name, None)):
            raise ProtocolError(f"{what} has no method {name}(); a plant needs "
                                f"{', '.join(REQUIRED)} and an `info` (docs/plants.md)")
    info = getattr(plant, "info", None)
    if not isinstance(info, PlantInfo):
        raise ProtocolError(f"{what}.info must be a workbench.plants.PlantInfo, "
                            f"got {type(info).__name__} (docs/plants.md)")
    if not info.command_min_v < info.command_max_v:
        raise ProtocolError(f"{what}.info: command range {info.command_min_v}…"
                            f"{info.command_max_v} V is empty")
    if not (math.isfinite(info.rate_hz) and info.rate_hz > 0):
        raise ProtocolError(f"{what}.info.rate_hz must be a positive number, got {info.rate_hz}")


def check_conformance(plant, *, seed: int = 7, n: int = 200) -> list[str]:
    """Exercise ``plant`` and list every way it breaks the protocol.

    ``n`` commands (half seeded-random over the command range widened by 20 % at each end,
    to exercise clipping and slew limiting, half a ramp across it) go through ``step`` one by
    one and through ``simulate`` as one block after a reset with ``seed``. Returns one
    message per problem; empty when the plant conforms.

    A plant with ``info.simulated`` false (a serial rig) is held to everything but the
    bit-identity and reproducibility of its measurements, which no real stage can give:
    its applied commands must still equal stepping's and reproduce, its readings be finite.
    """
    problems: list[str] = []
    try:
        check_protocol(plant, what=type(plant).__name__)
    except ProtocolError as exc:
        return [str(exc)]
    info: PlantInfo = plant.info
    lo, hi = info.command_min_v, info.command_max_v
    rng = np.random.default_rng(seed)
    # exceed the range at both ends, and jump, to exercise clipping and slew limiting
    commands = np.concatenate([rng.uniform(lo - 0.2 * (hi - lo), hi + 0.2 * (hi - lo), n // 2),
                               np.linspace(lo, hi, n - n // 2)])
    first = plant.reset(seed)
    if not isinstance(first, Sample) or first.t_ns != 0:
        problems.append(f"reset() must return the Sample at t_ns = 0, got {first!r}")
    stepped = [plant.step(float(u)) for u in commands]
    plant.reset(seed)
    block = plant.simulate(commands)
    expected = {T_NS.name, COMMAND.name, DISPLACEMENT.name} | {c.name for c in info.channels}
    if set(block) != expected:
        problems.append(f"simulate() columns {sorted(block)} != declared {sorted(expected)}")
        return problems
    period = info.period_ns
    t = np.array([s.t_ns for s in stepped])
    if not np.array_equal(t, period * np.arange(1, n + 1)):
        problems.append(f"step() times must advance by one period ({period} ns) from 0")
    if not np.array_equal(block[T_NS.name], t):
        problems.append("simulate() times differ from stepping")
    columns = {COMMAND.name: [s.command_v for s in stepped],
               DISPLACEMENT.name: [s.displacement_um for s in stepped]}
    for c in info.channels:
        if any(c.name not in s.states for s in stepped):
            problems.append(f"step() states lack declared channel {c.name!r}")
            continue
        columns[c.name] = [s.states[c.name] for s in stepped]
    for name, values in columns.items():
        if not info.simulated and name != COMMAND.name:
            # a real device's readings differ run to run: only the applied command (the
            # clamp) is deterministic; its measurements must still be finite numbers
            if not np.isfinite(np.asarray(values, dtype=np.float64)).all() or \
                    not np.isfinite(block[name]).all():
                problems.append(f"column {name!r} has non-finite values")
            continue
        if not np.array_equal(np.asarray(values, dtype=np.float64), block[name]):
            problems.append(f"simulate() column {name!r} is not bit-identical to stepping")
    applied = block[COMMAND.name]
    if applied.min() < lo or applied.max() > hi:
        problems.append(f"applied commands leave {lo}…{hi} V: the plant must clip")
    if math.isfinite(info.slew_v_per_s):
        steps = np.abs(np.diff(np.concatenate([[first.command_v], applied])))
        if steps.max() > info.slew_v_per_s * period * 1e-9 * (1 + 1e-9) + 1e-12:
            problems.append("applied commands change faster than info.slew_v_per_s")
    plant.reset(seed)
    again = plant.simulate(commands)
    reproducible = block if info.simulated else {COMMAND.name: block[COMMAND.name]}
    if any(not np.array_equal(again[k], reproducible[k]) for k in reproducible):
        problems.append(f"reset({seed}) does not reproduce the same run")
    for bad in (math.nan, math.inf):
        try:
            plant.step(bad)
        except (ValueError, RuntimeError):
            continue
        problems.append(f"step({bad}) must raise, not apply a non-finite command")
    return problems
