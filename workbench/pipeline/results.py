"""What the runner records of each stage (run.json, report.md)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from workbench.errors import WorkbenchError


class StageFailed(WorkbenchError, RuntimeError):
    """A stage exited non-zero; what finished before it stays valid and is reused next time."""


@dataclass
class StageResult:
    name: str
    command: list[str]
    status: str = "pending"  # ran | cached | serving | failed | interrupted | not run | not selected
    seconds: float = 0.0
    key: str = ""
    inputs: dict[str, str | None] = field(default_factory=dict)
    outputs: dict[str, str | None] = field(default_factory=dict)
    exit_code: int | None = None
    stdout: str = ""

    def record(self) -> dict[str, Any]:
        return {"name": self.name, "command": self.command, "status": self.status,
                "seconds": round(self.seconds, 3), "key": self.key, "inputs": self.inputs,
                "outputs": self.outputs, "exit_code": self.exit_code}
