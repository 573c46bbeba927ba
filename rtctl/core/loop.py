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

from rtctl.config import SafetyConfig
from rtctl.core.clocks import LoopClock
from rtctl.core.controllers import PIController
from rtctl.core.hal import RowSink, ServoHardware, Status
from rtctl.core.observers import FrictionObserver
from rtctl.core.references import Reference
from rtctl.core.safety import Supervisor
from rtctl.core.timing import LatencyHistogram
from rtctl.protocol.codec import AMP_ENABLED, AMP_FAULT

EventSink = Callable[[float, str, str, str], None]
WARN_INTERVAL_S = 1.0  # at most one warning of a kind per second


@dataclass
class StopFlag:
    """Set from a signal handler, read by the loop once a cycle. A handler that raised instead
    could fire anywhere, e.g. inside a queue's lock in python-can, and leave it held."""

    reason: str = ""


@dataclass
class LoopStats:
    cycles: int = 0
    overruns: int = 0
    skipped: int = 0
    lost_feedback: int = 0
    sum_sq_error: float = 0.0
    max_abs_error: float = 0.0
    stop_reason: str = ""
    safe_stop: bool = False  # the run ended because a safety check tripped
    interrupted: bool = False  # the run ended because it was asked to (a signal)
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
        safety: SafetyConfig | None = None,
        rad_per_count: float = 1e-6,
        should_stop: Callable[[], str | None] | None = None,
        max_consecutive_overruns: int = 0,
        stop_flag: StopFlag | None = None,
    ) -> None:
        self.hw = hardware
        self.pi = controller
        self.observer = observer
        self.reference = reference
        self.clock = clock
        self.period = period_s
        self.cycle_sink = cycle_sink
        self.events = events or (lambda t, level, kind, message: None)
        self.safety = safety or SafetyConfig()
        self.supervisor = Supervisor(self.safety, period_s, rad_per_count)
        self.should_stop = should_stop
        self.max_consecutive_overruns = max_consecutive_overruns
        self.stop_flag = stop_flag or StopFlag()
        self.stats = LoopStats()
        self._next_warning: dict[str, float] = {}

    def _warn(self, t: float, kind: str, message: str) -> None:
        if t >= self._next_warning.get(kind, -math.inf):
            self._next_warning[kind] = t + WARN_INTERVAL_S
            self.events(t, "warning", kind, message)

    def _stop(self, t: float, reason: str) -> None:
        self.stats.stop_reason = reason
        self.stats.safe_stop = True
        self.events(t, "error", "safe_stop", reason)

    def _starting(self, t: float, state: int, reset_asked: bool) -> tuple[str | None, bool]:
        """While waiting for the amplifier to enable: a stop reason, and whether a fault reset
        has now been asked for."""
        if state == AMP_FAULT:
            if not self.safety.reset_fault_at_start:
                return (
                    "amplifier in fault at start (set safety.reset_fault_at_start to clear it)"
                ), reset_asked
            if not reset_asked:
                self.hw.request_fault_reset()
                self.events(t, "info", "fault_reset", "asked the amplifier to clear its fault")
                return None, True
        if t > self.safety.enable_timeout_s:
            return (
                f"amplifier did not enable within {self.safety.enable_timeout_s:g} s",
                reset_asked,
            )
        return None, reset_asked

    def run(self, cycles: int) -> LoopStats:
        hw, pi, observer, clock = self.hw, self.pi, self.observer, self.clock
        supervisor = self.supervisor
        check = supervisor.check
        limit = supervisor.limit
        next_reference = self.reference.next
        measurement = hw.measurement
        period = self.period
        sink = self.cycle_sink.push if self.cycle_sink is not None else None
        should_stop = self.should_stop
        perf = time.perf_counter
        stats = self.stats
        ok = Status.OK
        add_wake = stats.wake_latency.add
        add_compute = stats.compute.add
        add_s2f = stats.sync_to_feedback.add
        running = False  # the amplifier has been seen enabled: closed-loop control is on
        reset_asked = False
        u = 0.0
        u_comp = 0.0
        velocity = measurement.velocity
        slew_seen = 0
        overruns_in_row = 0
        max_overruns = self.max_consecutive_overruns
        stop_flag = self.stop_flag
        k = 0
        clock.restart()
        while k < cycles:
            deadline = k * period
            woke = clock.wait_until(deadline)
            if stop_flag.reason:
                stats.stop_reason = stop_flag.reason
                stats.interrupted = True
                break
            t_wake = perf()
            status = hw.read()
            reference = next_reference()
            t_feedback = perf()
            reason = check(woke, status, measurement, running)
            if reason is None and should_stop is not None and k % 64 == 0:
                reason = should_stop()
            if reason is not None:
                self._stop(woke, reason)
                break
            if status == ok:
                velocity = measurement.velocity
                error = reference - velocity
                if not running and measurement.amplifier_state == AMP_ENABLED:
                    # Activation starts from the measured state: no integrator carried over,
                    # the observer's copy where the plant is.
                    running = True
                    pi.reset()
                    observer.reset(velocity)
                    supervisor.reset_command()
                    self.events(woke, "info", "enabled", f"amplifier enabled at cycle {k}")
                if running:
                    u_comp = observer.step(velocity, reference, period)
                    u = pi.step(error, period, u_comp)
                else:
                    u = 0.0
                    reason, reset_asked = self._starting(
                        woke, measurement.amplifier_state, reset_asked
                    )
                    if reason is not None:
                        self._stop(woke, reason)
                        break
            else:
                # Hold the last command for this cycle; the supervisor stops the run if
                # feedback stays away.
                stats.lost_feedback += 1
                error = reference - velocity
                self._warn(woke, "lost_feedback", f"no valid feedback ({status.name})")
            u = limit(u)
            if supervisor.counts.slew_limited != slew_seen:
                slew_seen = supervisor.counts.slew_limited
                self._warn(woke, "limit", "slew limit acting on the command")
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
            if not overrun:
                overruns_in_row = 0
            else:
                stats.overruns += 1
                overruns_in_row += 1
                if max_overruns and overruns_in_row >= max_overruns:
                    self._stop(
                        after, f"{overruns_in_row} consecutive overruns (limit {max_overruns})"
                    )
                    break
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
