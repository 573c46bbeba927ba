"""Settings that change while the loop runs: live (`rtctl tune`, through the control socket)
and scheduled (`schedule:` in the config), applied at a cycle boundary, a whole set at once.

`ChangeFeed` is where the two meet. It owns the effective config. The control socket's
thread only drops a request into the inbox; the loop plans it (through the schema, against
the effective config) in the slack after it has sent a cycle's command, and applies it at the
next cycle boundary: the socket's thread never holds the interpreter while the loop computes.
A scheduled set is planned when its time comes (so a live change made before it is kept).
The loop asks once a cycle (a float compare and two deques' truth values) and hands each
section a due set changes to the part that owns it (its `apply`: the controller stage, the
compensation, the reference, the supervisor); what was applied is recorded and answered after
that cycle's command is out.
"""

from __future__ import annotations

import math
import threading
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from rtctl.config import RunConfig
from rtctl.config.changes import ChangeSet, plan, plan_schedule
from rtctl.errors import ConfigError


@dataclass
class Applied:
    """What happened to one live set: filled in by the loop, waited for by the socket."""

    done: threading.Event = field(default_factory=threading.Event)
    cycle: int = -1
    t: float = math.nan
    error: str | None = None  # refused (a config error), or the loop stopped first
    config_error: bool = False


@dataclass
class Request:
    assignments: Mapping[str, Any]
    received_t: float
    applied: Applied


@dataclass
class Pending:
    changes: ChangeSet
    received_t: float | None  # on the loop's clock; None for a scheduled set
    applied: Applied | None = None


class ChangeFeed:
    def __init__(self, config: RunConfig, *, retunable_params: bool = True) -> None:
        self._lock = threading.Lock()
        self.config = config  # effective: after every set accepted so far
        self.retunable_params = retunable_params
        self.inbox: deque[Request] = deque()  # live sets as received, not yet planned
        self.pending: deque[Pending] = deque()  # planned, to apply at the next boundary
        # The schedule, planned once at start to prove it valid (the config's check did
        # the same); each entry is planned again against the effective config when due.
        self._schedule = [
            (t, {c.key: c.new for c in cs.changes}) for t, cs in plan_schedule(config)
        ]
        self._next = 0
        self.next_t = self._schedule[0][0] if self._schedule else math.inf
        self.closed = False

    def submit(self, assignments: Mapping[str, Any], received_t: float) -> Applied:
        """Queue a live set as received (any thread); wait on the result's `done`."""
        applied = Applied()
        with self._lock:
            if self.closed:
                applied.error = "the run has ended"
                applied.done.set()
            else:
                self.inbox.append(Request(assignments, received_t, applied))
        return applied

    def plan_inbox(self, most: int = 4) -> None:
        """Plan up to `most` received sets against the effective config (the loop's thread,
        after a command is out): accepted ones wait for the next cycle boundary, refused
        ones are answered with the config's one-line error, nothing of them applied."""
        for _ in range(most):
            with self._lock:
                if not self.inbox:
                    return
                request = self.inbox.popleft()
                try:
                    changes = plan(
                        self.config,
                        request.assignments,
                        "tune",
                        retunable_params=self.retunable_params,
                    )
                except ConfigError as exc:
                    request.applied.error, request.applied.config_error = str(exc), True
                    request.applied.done.set()
                    continue
                self.config = changes.config
                self.pending.append(Pending(changes, request.received_t, request.applied))

    def due(self, t: float) -> list[Pending | str]:
        """The sets to apply at the cycle at time t, in order; a scheduled set that can no
        longer be applied (a live change tightened past it) comes back as its reason."""
        out: list[Pending | str] = []
        with self._lock:
            while self.pending:
                out.append(self.pending.popleft())
            while self._next < len(self._schedule) and self._schedule[self._next][0] <= t:
                when, assignments = self._schedule[self._next]
                self._next += 1
                try:
                    changes = plan(self.config, assignments, "schedule")
                except ConfigError as exc:
                    out.append(f"scheduled change at {when:g} s refused: {exc}")
                    continue
                self.config = changes.config
                out.append(Pending(changes, None))
            self.next_t = (
                self._schedule[self._next][0] if self._next < len(self._schedule) else math.inf
            )
        return out

    def close(self, reason: str) -> None:
        """The loop has stopped: refuse what comes, and answer what is still queued."""
        with self._lock:
            self.closed = True
            waiting = [r.applied for r in self.inbox] + [p.applied for p in self.pending]
            self.inbox.clear()
            self.pending.clear()
        for applied in waiting:
            if applied is not None:
                applied.error = reason
                applied.done.set()
