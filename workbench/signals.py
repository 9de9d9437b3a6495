"""Channel names, units and dtypes: the one place they are spelled.

Logs, datasets, the CLI and (later) Rerun entity paths all derive their column names from the
`Channel` objects below; nothing else types ``"displacement"``.

Column names carry the *role* of a signal (``command``, ``displacement``); its unit travels
beside it. That keeps one name for a quantity whose unit differs between sources (an imported
record may be driven in newtons), while the Python plant API, whose units are fixed by the
protocol, keeps units in its names (``command_v``, ``displacement_um``).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

# The largest magnitude a sample of any channel may hold, in any unit: far beyond any
# measurement, and small enough that squares and sums of squares over a dataset stay finite
# (statistics, least squares). Imports and dataset builds refuse larger values by row.
MAX_ABS_VALUE = 1e100


class Role(str, Enum):
    TIME = "time"
    COMMAND = "command"  # what was applied to the plant
    MEASUREMENT = "measurement"  # what a controller would receive
    TRUTH = "truth"  # simulator-only ground truth
    STATE = "state"  # other simulator states worth logging
    REFERENCE = "reference"


@dataclass(frozen=True)
class Channel:
    name: str
    unit: str
    role: Role
    description: str
    dtype: str = "<f8"  # numpy dtype string, little-endian

    def as_dict(self) -> dict[str, str]:
        return {"name": self.name, "unit": self.unit, "role": self.role.value,
                "description": self.description, "dtype": self.dtype}


T_NS = Channel("t_ns", "ns", Role.TIME, "sample time since the plant's reset", dtype="<i8")
COMMAND = Channel("command", "V", Role.COMMAND,
                  "command applied over the period ending at t_ns, after clipping and slew limiting")
DISPLACEMENT = Channel("displacement", "um", Role.MEASUREMENT,
                       "displacement as the controller receives it at t_ns (sensor, delay, noise)")
TRUE_DISPLACEMENT = Channel("true_displacement", "um", Role.TRUTH,
                            "simulated true displacement of the actuator at t_ns")
PIEZO_VOLTAGE = Channel("piezo_voltage", "V", Role.STATE,
                        "voltage across the stack after the amplifier's dynamics")
END_EFFECTOR = Channel("end_effector", "um", Role.MEASUREMENT,
                       "end-effector displacement as the controller receives it")
TRUE_END_EFFECTOR = Channel("true_end_effector", "um", Role.TRUTH,
                            "simulated true end-effector displacement")
REFERENCE = Channel("reference", "um", Role.REFERENCE, "reference the controller tracks")

SAMPLE_TOPIC = "/samples"
PREVIEW_TOPIC = "/preview"

BY_NAME: dict[str, Channel] = {c.name: c for c in (
    T_NS, COMMAND, DISPLACEMENT, TRUE_DISPLACEMENT, PIEZO_VOLTAGE, END_EFFECTOR,
    TRUE_END_EFFECTOR, REFERENCE)}
