"""`LoopTimer`: the one pacing rule for every fixed-rate loop.

Deadlines are absolute (start + k·period), so a late iteration does not shift later ones; an
iteration that finds its deadline already passed by more than a period counts as an overrun.
"""

from __future__ import annotations

import time


class LoopTimer:
    def __init__(self, period_ns: int):
        self.period_ns = period_ns
        self.start_ns = time.monotonic_ns()
        self.ticks = 0
        self.overruns = 0
        self.worst_late_ns = 0

    def wait(self) -> bool:
        """Sleep until the next deadline; True if this tick was already overdue."""
        self.ticks += 1
        deadline = self.start_ns + self.ticks * self.period_ns
        now = time.monotonic_ns()
        late = now - deadline
        if late > 0:
            self.worst_late_ns = max(self.worst_late_ns, late)
            if late > self.period_ns:
                self.overruns += 1
                return True
            return False
        time.sleep(-late * 1e-9)
        return False

    def stats(self) -> dict[str, float]:
        return {"ticks": self.ticks, "overruns": self.overruns,
                "worst_late_ms": self.worst_late_ns * 1e-6}
