"""The fixed-rate control loop: read, control, write, record; the loop owns time.

Deadlines are absolute (k·period from the start), so lateness never accumulates. A missed
deadline counts as an overrun; if the loop falls a whole period behind, it skips the deadlines it
missed (the reference skips with it) rather than running a burst of late cycles.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from rtctl.clocks import LoopClock
from rtctl.control import PIController
from rtctl.hal import RowSink, ServoHardware, Status
from rtctl.observers import FrictionObserver
from rtctl.references import Reference
from rtctl.timing import LatencyHistogram

EventSink = Callable[[float, str, str, str], None]
WARN_INTERVAL_S = 1.0  # at most one warning of a kind per second


@dataclass
class LoopStats:
    cycles: int = 0
    overruns: int = 0
    skipped: int = 0
    lost_feedback: int = 0
    sum_sq_error: float = 0.0
    max_abs_error: float = 0.0
    stop_reason: str = ""
    wake_latency: LatencyHistogram = field(default_factory=LatencyHistogram)
    compute: LatencyHistogram = field(default_factory=LatencyHistogram)
    sync_to_feedback: LatencyHistogram = field(default_factory=LatencyHistogram)

    @property
    def mse(self) -> float:
        return self.sum_sq_error / self.cycles if self.cycles else math.nan


class ControlLoop:
    def __init__(
        self,
        hardware: ServoHardware,
        controller: PIController,
        observer: FrictionObserver,
        reference: Reference,
        clock: LoopClock,
        period_s: float,
        *,
        cycle_sink: RowSink | None = None,
        events: EventSink | None = None,
        max_lost_feedback: int = 10,
    ) -> None:
        self.hw = hardware
        self.pi = controller
        self.observer = observer
        self.reference = reference
        self.clock = clock
        self.period = period_s
        self.cycle_sink = cycle_sink
        self.events = events or (lambda t, level, kind, message: None)
        self.max_lost_feedback = max_lost_feedback
        self.stats = LoopStats()
        self._next_warning: dict[str, float] = {}

    def _warn(self, t: float, kind: str, message: str) -> None:
        if t >= self._next_warning.get(kind, -math.inf):
            self._next_warning[kind] = t + WARN_INTERVAL_S
            self.events(t, "warning", kind, message)

    def run(self, cycles: int) -> LoopStats:
        hw, pi, observer, clock = self.hw, self.pi, self.observer, self.clock
        next_reference = self.reference.next
        measurement = hw.measurement
        period = self.period
        sink = self.cycle_sink.push if self.cycle_sink is not None else None
        perf = time.perf_counter
        stats = self.stats
        ok = Status.OK
        add_wake = stats.wake_latency.add
        add_compute = stats.compute.add
        add_s2f = stats.sync_to_feedback.add
        lost_in_row = 0
        primed = False
        u = 0.0
        velocity = measurement.velocity
        k = 0
        clock.restart()
        while k < cycles:
            deadline = k * period
            woke = clock.wait_until(deadline)
            t_wake = perf()
            status = hw.read()
            reference = next_reference()
            t_feedback = perf()
            if status == ok:
                lost_in_row = 0
                velocity = measurement.velocity
                if not primed:
                    # The observer's copy starts where the plant is, not at zero deflection.
                    observer.reset(velocity)
                    primed = True
                error = reference - velocity
                u_comp = observer.step(velocity, reference, period)
                u = pi.step(error, period, u_comp)
            else:
                # Hold the last command for this cycle; stop if feedback stays away.
                lost_in_row += 1
                stats.lost_feedback += 1
                error = reference - velocity
                u_comp = observer.estimate
                self._warn(woke, "lost_feedback", f"no valid feedback ({status.name})")
                if lost_in_row > self.max_lost_feedback:
                    stats.stop_reason = (
                        f"no valid feedback for {lost_in_row} cycles "
                        f"(limit {self.max_lost_feedback})"
                    )
                    break
            hw.write(u)
            t_sent = perf()
            wake_latency = woke - deadline
            after = clock.now()
            overrun = after > deadline + period
            stats.cycles += 1
            wake_us = wake_latency * 1e6
            compute_us = (t_sent - t_feedback) * 1e6
            s2f_us = measurement.sync_to_feedback_s * 1e6
            add_wake(wake_us)
            add_compute(compute_us)
            add_s2f(s2f_us)
            stats.sum_sq_error += error * error
            if abs(error) > stats.max_abs_error:
                stats.max_abs_error = abs(error)
            if sink is not None:
                sink(
                    woke,
                    k,
                    reference,
                    velocity,
                    error,
                    u,
                    pi.u_pi,
                    u_comp,
                    measurement.position,
                    status,
                    wake_us,
                    s2f_us,
                    compute_us,
                    wake_us + (t_sent - t_wake) * 1e6,
                    1.0 if overrun else 0.0,
                )
            k += 1
            if overrun:
                stats.overruns += 1
                behind = int((after - deadline) / period)  # whole periods already gone
                if behind > 1:
                    skip = min(behind - 1, cycles - k)
                    for _ in range(skip):
                        next_reference()
                    k += skip
                    stats.skipped += skip
                self._warn(after, "overrun", f"cycle {k - 1} overran its period")
        if not stats.stop_reason:
            stats.stop_reason = "completed"
        return stats
