"""The fixed-rate control loop: read → update → write → record, each cycle; the loop owns time.

Deadlines are absolute (k·period from the start), so lateness never accumulates. A missed
deadline counts as an overrun; if the loop falls a whole period behind, it skips the deadlines it
missed (the reference skips with it) rather than running a burst of late cycles.

The command is the controller's (`u_pi`) plus the friction observer's compensation (`u_comp`),
clamped to the output limit, then slew-limited. Until the amplifier reports enabled it is zero;
while feedback is missing the last command is held.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Final, Protocol

from rtctl.config import SafetyConfig
from rtctl.core.amplifier import AmplifierHandshake, Phase
from rtctl.core.clocks import LoopClock
from rtctl.core.controllers import ControllerStage
from rtctl.core.estimators import VelocityEstimator
from rtctl.core.hal import DriveState, EventSink, RowSink, ServoHardware, Status
from rtctl.core.observers import Compensation
from rtctl.core.references import Reference
from rtctl.core.retuning import ChangeFeed, Pending
from rtctl.core.safety import Supervisor
from rtctl.core.stats import LoopStats, TrackingEvaluator
from rtctl.telemetry.topics import CYCLE_RECORD, keyword_packer

# (t, cycle, key, old, new, source, received_t): one setting changed while running.
ParamSink = Callable[[float, int, str, object, object, str, "float | None"], None]
# Module constants: an enum member is an attribute lookup on its class at each use.
# Final: compiled (tools/build_native.py), a constant is a C static, not a lookup per use.
_OK: Final = Status.OK
_ENABLED: Final = Phase.ENABLED
_RUNNING: Final = Phase.RUNNING
_WAITING: Final = Phase.WAITING
_STOP: Final = Phase.STOP
_DRIVE_ENABLED: Final = DriveState.ENABLED
WARN_INTERVAL_S: Final = 1.0  # at most one warning of a kind per second


def _no_event(t: float, level: str, kind: str, message: str) -> None:
    pass


def _no_param(
    t: float, cycle: int, key: str, old: object, new: object, source: str, received: float | None
) -> None:
    pass


@dataclass(frozen=True)
class LoopSinks:
    """What a run records of its loop, and where; None: nowhere. `cycles`: one row a cycle
    (topics.CYCLE_RECORD); `events`: what happened, a line each; `params`: each setting changed
    while running; `stop_request`: asked every 64 cycles, a reason to stop (the recorder's
    failure: a full disk) or None."""

    cycles: RowSink | None = None
    events: EventSink | None = None
    params: ParamSink | None = None
    stop_request: Callable[[], str | None] | None = None


class Tunable(Protocol):
    """A part of the loop that owns a config section's live changes: handed the new section at a
    cycle boundary, and the velocity the loop last estimated (for a part that starts afresh
    from where the plant is)."""

    def apply(self, section: Any, velocity: float) -> None: ...


@dataclass
class StopFlag:
    """Set from a signal handler, read by the loop once a cycle. A handler that raised instead
    could fire anywhere, e.g. inside a queue's lock in python-can, and leave it held."""

    reason: str = ""


class ControlLoop:
    def __init__(
        self,
        hardware: ServoHardware,
        controller: ControllerStage,
        compensation: Compensation,
        reference: Reference,
        clock: LoopClock,
        period_s: float,
        *,
        estimator: VelocityEstimator | None = None,
        true_velocity: Callable[[], float] | None = None,
        sinks: LoopSinks | None = None,
        safety: SafetyConfig | None = None,
        rad_per_count: float = 1e-6,
        max_consecutive_overruns: int = 0,
        stop_flag: StopFlag | None = None,
        changes: ChangeFeed | None = None,
    ) -> None:
        self.hw = hardware
        self.measurement = hardware.measurement
        self.stage = controller
        self.controller = controller.controller
        self.compensation = compensation
        self.estimator = estimator
        self.estimating = False  # the estimator has been reset from a first valid reading
        self.reference = reference
        self.clock = clock
        self.period = period_s
        sinks = sinks or LoopSinks()
        self.events = sinks.events or _no_event
        self.params = sinks.params or _no_param
        self.stop_request = sinks.stop_request
        # An excitation that knows when it has done its work (a breakaway ramp once the load
        # slides) ends the run there, completed, instead of idling out its planned duration.
        self.finished: Callable[[], bool] | None = getattr(self.controller, "finished", None)
        self.supervisor = Supervisor(safety or SafetyConfig(), rad_per_count, period_s)
        self.slew = self.supervisor.slew  # the supervisor's: it retunes it, never replaces it
        self.amplifier = AmplifierHandshake(
            self.supervisor.cfg, self._ask_fault_reset, hardware.describe_fault
        )
        self.max_consecutive_overruns = max_consecutive_overruns
        self.stop_flag = stop_flag or StopFlag()
        self.stats = LoopStats()
        self.evaluator = TrackingEvaluator(self.stats, true_velocity)
        self.changes = changes
        # Each tunable section's owner: a planned set is handed to them section by section.
        self.owners: dict[str, Tunable] = {
            "controller": controller,
            "observer": compensation,
            "reference": reference,
            "safety": self.supervisor,
        }
        self._announce: list[tuple[float, int, Pending]] = []  # applied, not yet recorded
        self._add_wake = self.stats.wake_latency.add
        self._add_compute = self.stats.compute.add
        self._add_s2f = self.stats.sync_to_feedback.add
        # The record is packed by field name, in the order topics.CYCLE_RECORD gives.
        cycles = sinks.cycles
        self.record_row = keyword_packer(CYCLE_RECORD, cycles.push) if cycles else None
        self._next_warning: dict[str, float] = {}
        # The cycle's values, kept from one cycle to the next (held on lost feedback).
        self.velocity = self.measurement.velocity
        self.error = 0.0
        self.u_pi = 0.0
        self.u_comp = 0.0
        self.command = 0.0
        self.failed_writes_in_row = 0
        self.overruns_in_row = 0
        self._cycles = 0

    # -- the cycle -------------------------------------------------------------------------------
    def run(self, cycles: int) -> LoopStats:
        read, write = self.hw.read, self.hw.write
        update, written, record = self.update, self.written, self.record
        evaluate = self.evaluator.add
        next_reference = self.reference.next
        wait_until, period, perf = self.clock.wait_until, self.period, time.perf_counter
        now = self.clock.now
        stop_flag, stats = self.stop_flag, self.stats
        changes = self.changes
        finished = self.finished
        k = 0
        self._cycles = cycles
        self.clock.restart()
        while k < cycles:
            deadline = k * period
            woke = wait_until(deadline)
            if stop_flag.reason:
                stats.stop_reason, stats.interrupted = stop_flag.reason, True
                break
            t_wake = perf()
            status = read()
            reference = next_reference()
            t_feedback = perf()
            reason = update(woke, k, status, reference)
            if reason is None:
                sent = write(self.command)
                if sent is not _OK or self.failed_writes_in_row:
                    reason = written(woke, sent)
            if reason is not None:
                self._stop(woke, reason)
                break
            t_sent = perf()
            if changes is not None and (self._announce or changes.inbox):
                self.after_send(changes)
            after = now()
            if self.amplifier.phase >= _ENABLED:  # controlling (a stop never reaches here)
                evaluate(reference, self.error)
            overrun = after > deadline + period
            record(k, deadline, woke, status, reference, t_wake, t_feedback, t_sent, overrun)
            k += 1
            if overrun:
                if self._overran(after):
                    break
                k = self._skip_missed(k, deadline, after)
            else:
                self.overruns_in_row = 0
            if finished is not None and not k & 63 and finished():
                break
        if not stats.stop_reason:
            stats.stop_reason = "completed"
        if changes is not None:
            self.after_send(changes)  # what the last cycle applied is recorded and answered
            changes.close(f"the run ended ({stats.stop_reason})")
        return stats

    def update(self, t: float, k: int, status: Status, reference: float) -> str | None:
        """This cycle's command into `self.command`, or the reason to stop."""
        changes = self.changes
        if changes is not None and (changes.pending or t >= changes.next_t):
            self.apply_changes(t, k, changes)
        m = self.measurement
        reason = self.supervisor.check(t, status, m)
        if reason is None and self.stop_request is not None and k % 64 == 0:
            reason = self.stop_request()
        if reason is not None:
            return reason
        if status is not _OK:
            # Hold the last command for this cycle; the supervisor stops the run if feedback
            # stays away.
            self.stats.lost_feedback += 1
            self.error = reference - self.velocity
            self._warn(t, "lost_feedback", f"no valid feedback ({status.name})")
            return None
        estimator = self.estimator
        if estimator is None:
            velocity = m.velocity
        elif self.estimating:
            # The command and the friction estimate applied over the interval just ended.
            velocity = estimator.update(m.counts, m.sample_interval_s, self.command, self.u_comp)
        else:
            estimator.reset(m.counts, m.velocity)
            self.estimating = True
            velocity = m.velocity
        self.velocity = velocity
        self.error = reference - velocity
        amplifier = self.amplifier
        # Running and still enabled needs no transition: the handshake is asked only otherwise.
        if amplifier.phase is not _RUNNING or m.drive_state != _DRIVE_ENABLED:
            phase = amplifier.observe(t, m)
            if phase is _WAITING:
                self.command = 0.0
                return None
            if phase is _STOP:
                return amplifier.reason
        if amplifier.phase is _ENABLED:
            # Activation starts from the measured state: the controller afresh, the observer's
            # copy where the plant is, the slew limit from zero.
            self.controller.reset(velocity)
            self.compensation.observer.reset(velocity)
            self.slew.reset()
            self.events(t, "info", "enabled", f"amplifier enabled at cycle {k}")
        period = self.period
        u_comp = self.u_comp = self.compensation.observer.step(velocity, reference, period)
        try:
            u_pi = self.controller.update(reference, velocity, period)
        except Exception as exc:  # a user's controller: any exception is a safe stop
            return f"controller {self.stage.name} raised {type(exc).__name__}: {exc}"
        if not math.isfinite(u_pi):
            return f"controller {self.stage.name} returned {u_pi}"
        self.u_pi = u_pi
        u = u_pi + u_comp
        limit = self.stage.output_limit
        if u > limit or u < -limit:  # counted: a run held at the limit is not tracking
            u = limit if u > 0.0 else -limit
            self.stats.saturated_cycles += 1
        command = self.command = self.slew.limit(u)
        if command != u:
            self._warn(t, "limit", "slew limit acting on the command")
        return None

    def written(self, t: float, status: Status) -> str | None:
        """Act on what `write` returned: a refused command stops at once; commands the bus
        would not take are tolerated as long as lost feedback is."""
        if status == Status.OK:
            self.failed_writes_in_row = 0
            return None
        if status == Status.INACTIVE:
            return "the hardware refused the command: not active"
        self.stats.failed_writes += 1
        self.failed_writes_in_row += 1
        limit = self.supervisor.cfg.max_lost_feedback
        if self.failed_writes_in_row > limit:
            return f"command not sent for {self.failed_writes_in_row} cycles (limit {limit})"
        self._warn(t, "send_error", f"command not sent ({status.name})")
        return None

    def record(
        self,
        k: int,
        deadline: float,
        woke: float,
        status: Status,
        reference: float,
        t_wake: float,
        t_feedback: float,
        t_sent: float,
        overrun: bool,
    ) -> None:
        """Count the cycle, its timing, and hand its record to the sink."""
        self.stats.cycles += 1
        wake_us = (woke - deadline) * 1e6
        compute_us = (t_sent - t_feedback) * 1e6
        s2f_us = self.measurement.sync_to_feedback_s * 1e6
        self._add_wake(wake_us)
        self._add_compute(compute_us)
        self._add_s2f(s2f_us)
        if self.record_row is not None:
            self.record_row(
                t=woke,
                cycle=k,
                reference=reference,
                velocity=self.velocity,
                error=self.error,
                u=self.command,
                u_pi=self.u_pi,
                u_comp=self.u_comp,
                position=self.measurement.position,
                status=status,
                wake_latency_us=wake_us,
                sync_to_feedback_us=s2f_us,
                compute_us=compute_us,
                command_sent_us=wake_us + (t_sent - t_wake) * 1e6,
                overrun=1.0 if overrun else 0.0,
            )

    def _overran(self, after: float) -> bool:
        """Count an overrun; True when consecutive overruns stop the run (a safe stop)."""
        self.stats.overruns += 1
        self.overruns_in_row += 1
        most = self.max_consecutive_overruns
        if most and self.overruns_in_row >= most:
            self._stop(after, f"{self.overruns_in_row} consecutive overruns (limit {most})")
            return True
        return False

    def _skip_missed(self, k: int, deadline: float, after: float) -> int:
        """The next cycle's index after a late one: the deadlines wholly gone are skipped (the
        reference skips with them) rather than run as a burst of late cycles."""
        period = self.period
        behind = int((after - deadline) / period)  # whole periods already gone
        if behind > 1:
            skip = min(behind - 1, self._cycles - k)
            for _ in range(skip):
                self.reference.next()
            k += skip
            self.stats.skipped += skip
        self._warn(after, "overrun", f"cycle {k - 1} overran its period")
        return k

    # -- helpers ---------------------------------------------------------------------------------
    def apply_changes(self, t: float, k: int, feed: ChangeFeed) -> None:
        """Every set that is due, each whole, before this cycle's command is computed; the
        record and the answer wait until the command is out (`after_send`)."""
        for item in feed.due(t):
            if isinstance(item, str):
                self.events(t, "warning", "params", item)
                continue
            new = item.changes.config
            for name in item.changes.sections():
                self.owners[name].apply(getattr(new, name), self.velocity)
            self._announce.append((t, k, item))

    def after_send(self, feed: ChangeFeed) -> None:
        """In the cycle's slack: record and answer what was applied, plan what arrived."""
        for t, k, item in self._announce:
            changes = item.changes
            for c in changes.changes:
                self.params(t, k, c.key, c.old, c.new, changes.source, item.received_t)
            text = ", ".join(f"{c.key} {c.old!r} -> {c.new!r}" for c in changes.changes)
            self.events(t, "info", "params", f"{text} ({changes.source}, cycle {k})")
            if item.applied is not None:
                item.applied.cycle, item.applied.t = k, t
                item.applied.done.set()
        self._announce.clear()
        if feed.inbox:
            feed.plan_inbox()

    def _ask_fault_reset(self, t: float) -> None:
        self.hw.request_fault_reset()
        self.events(t, "info", "fault_reset", "asked the amplifier to clear its fault")

    def _warn(self, t: float, kind: str, message: str) -> None:
        if t >= self._next_warning.get(kind, -math.inf):
            self._next_warning[kind] = t + WARN_INTERVAL_S
            self.events(t, "warning", kind, message)

    def _stop(self, t: float, reason: str) -> None:
        self.stats.stop_reason = reason
        self.stats.safe_stop = True
        self.hw.quick_stop()  # the drive stops its own way now; the run's close disables it
        self.events(t, "error", "safe_stop", reason)
