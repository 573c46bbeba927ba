"""Clocks the loop owns and injects: virtual time in lockstep, monotonic time on the rig.

Both count seconds from the start of the run. Nothing else in the loop reads a clock behind
the loop's back; the driver and the simulated device are handed `now`.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Protocol


class LoopClock(Protocol):
    def now(self) -> float: ...

    def restart(self) -> None: ...

    def wait_until(self, deadline: float) -> float:
        """Return at `deadline` or as soon after as possible; return the time of waking."""


class LockstepClock:
    """Virtual time: waiting is instant, and time is exactly the deadline waited for.

    `pace`, if given, is what keeps a lockstep run from outrunning its logger: it blocks
    until the logger has room and returns how many more cycles may run before it must be
    asked again (see Recorder.wait_for_room). Virtual time may wait; a record may not be lost.
    """

    def __init__(self, pace: Callable[[], int] | None = None) -> None:
        self.t = 0.0
        self.pace = pace
        self._cycles_allowed = 0

    def restart(self) -> None:
        self.t = 0.0

    def now(self) -> float:
        return self.t

    def wait_until(self, deadline: float) -> float:
        if self.pace is not None:
            if self._cycles_allowed <= 0:
                self._cycles_allowed = self.pace()
            self._cycles_allowed -= 1
        if deadline > self.t:
            self.t = deadline
        return self.t


class RealtimeClock:
    """Monotonic time with absolute deadlines: sleep until `spin_s` before the deadline, then
    spin, because a plain sleep here wakes about 0.1 ms late at the median."""

    def __init__(self, spin_s: float = 0.0) -> None:
        self.spin_s = spin_s
        self._t0 = time.monotonic()

    def restart(self) -> None:
        """Make now the start of the run (call right before the first cycle)."""
        self._t0 = time.monotonic()

    def now(self) -> float:
        return time.monotonic() - self._t0

    def wait_until(self, deadline: float) -> float:
        target = self._t0 + deadline
        remaining = target - time.monotonic() - self.spin_s
        if remaining > 0.0:
            time.sleep(remaining)
        now = time.monotonic()
        while now < target:
            now = time.monotonic()
        return now - self._t0
