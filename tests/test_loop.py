"""The loop's logic with plumbing stand-ins: the clock, overruns, lost feedback, the record."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import pytest

from rtctl.config import ControllerConfig, SafetyConfig
from rtctl.core.clocks import LockstepClock
from rtctl.core.controllers import ControllerStage
from rtctl.core.hal import DriveState, LinkCounters, Measurement, Status
from rtctl.core.loop import ControlLoop, LoopSinks
from rtctl.core.observers import Compensation, NoObserver
from rtctl.core.references import Constant
from rtctl.core.regimes import NEAR_ZERO_RAD_S


@dataclass
class EchoHardware:
    """A plumbing stand-in (not a simulation): reports `velocity`, fails cycles on request."""

    velocity: float = 0.0
    fail: set[int] = field(default_factory=set)
    # enabled from the start, and a heartbeat that never ages
    measurement: Measurement = field(
        default_factory=lambda: Measurement(drive_state=DriveState.ENABLED, heartbeat_t=1e9)
    )
    counters: LinkCounters = field(default_factory=LinkCounters)
    writes: list[float] = field(default_factory=list)
    reads: int = 0
    on_read: object = None
    refuse_writes: set[int] = field(default_factory=set)  # cycles whose command the bus refuses

    @property
    def active(self) -> bool:
        return True

    def configure(self) -> None: ...
    def activate(self) -> None: ...
    def deactivate(self) -> None: ...
    def shutdown(self) -> None: ...
    def request_fault_reset(self) -> None: ...
    def quick_stop(self) -> None: ...
    def describe_fault(self, code: int) -> str:
        return f"code {code}"

    def is_watchdog_fault(self, code: int) -> bool:
        return False

    def read(self) -> Status:
        k = self.reads
        self.reads += 1
        if callable(self.on_read):
            self.on_read(k)
        if k in self.fail:
            return Status.NO_FEEDBACK
        self.measurement.velocity = self.velocity
        return Status.OK

    def write(self, command: float) -> Status:
        self.writes.append(command)
        return Status.BUS_ERROR if len(self.writes) - 1 in self.refuse_writes else Status.OK


class Rows:
    """What a loop recorded: its cycle rows and its events."""

    def __init__(self) -> None:
        self.rows: list[tuple[float, ...]] = []
        self.events: list[tuple[float, str, str, str]] = []

    def push(self, *values: float) -> bool:
        self.rows.append(values)
        return True


def _loop(hw: EchoHardware, clock: object = None, **kw: object) -> tuple[ControlLoop, Rows]:
    rows = Rows()
    loop = ControlLoop(
        hw,
        ControllerStage(ControllerConfig(kp=2.0, ki=10.0, output_limit=5.0)),
        Compensation(NoObserver()),
        Constant(1.0),
        clock or LockstepClock(),
        0.01,
        sinks=LoopSinks(cycles=rows, events=lambda *e: rows.events.append(e)),
        **kw,
    )  # type: ignore[arg-type]
    return loop, rows


def test_pi_commands_and_record_in_lockstep() -> None:
    hw = EchoHardware(velocity=0.5)
    loop, rows = _loop(hw)
    stats = loop.run(3)
    # e = 0.5 each cycle; u_k = 2·0.5 + 10·0.5·0.01·k
    assert hw.writes == pytest.approx([1.0, 1.05, 1.1])
    assert [r[0] for r in rows.rows] == pytest.approx([0.0, 0.01, 0.02])  # t on the clock
    assert [r[1] for r in rows.rows] == [0, 1, 2]
    assert stats.mse == pytest.approx(0.25) and stats.max_abs_error == pytest.approx(0.5)
    assert stats.overruns == 0 and stats.stop_reason == "completed"


def test_lost_feedback_holds_the_command_then_stops_safely() -> None:
    hw = EchoHardware(velocity=0.5, fail=set(range(2, 100)))
    loop, rows = _loop(hw, safety=SafetyConfig(max_lost_feedback=3))
    stats = loop.run(50)
    assert hw.writes[2:] == [hw.writes[1]] * 3  # held while feedback is missing
    assert stats.lost_feedback == 3 and stats.cycles == 5  # the 4th in a row stops it
    assert "no valid feedback for 4 cycles" in stats.stop_reason and stats.safe_stop
    assert [r[9] for r in rows.rows] == [0, 0, 1, 1, 1]  # the status column
    warnings = [e for e in rows.events if e[2] == "lost_feedback"]
    assert len(warnings) == 1  # rate-limited to one per second


def test_a_few_lost_frames_are_ridden_through() -> None:
    hw = EchoHardware(velocity=0.5, fail={3, 7, 8})
    loop, _ = _loop(hw, safety=SafetyConfig(max_lost_feedback=3))
    stats = loop.run(20)
    assert stats.stop_reason == "completed" and stats.lost_feedback == 3


def test_overruns_are_counted_and_whole_missed_periods_skipped() -> None:
    clock = LockstepClock()  # waits return at the deadline, or at `t` if work ran past it
    hw = EchoHardware()

    def slow(k: int) -> None:
        if k == 2:
            clock.t += 0.015  # cycle 2 takes 1.5 periods: an overrun, nothing to skip
        if k == 4:
            clock.t += 0.035  # cycle 3's work... cycle 4 takes 3.5 periods: skip 2 deadlines

    hw.on_read = slow
    loop, rows = _loop(hw, clock=clock)
    stats = loop.run(10)
    assert stats.overruns == 2
    assert stats.skipped == 2
    assert stats.cycles + stats.skipped == 10
    assert [int(r[1]) for r in rows.rows] == [0, 1, 2, 3, 4, 7, 8, 9]
    wake_late = [r[10] for r in rows.rows]
    assert wake_late[3] == pytest.approx(0.5 * 0.01 * 1e6)  # cycle 3 woke 5 ms late


def test_latency_histogram_percentiles() -> None:
    from rtctl.core.timing import LatencyHistogram

    hist = LatencyHistogram()
    for us in range(1000):  # 0.5, 1.5, ... 999.5 µs: uniform
        hist.add(us + 0.5)
    hist.add(50000.0)  # one huge stall lands in the overflow bin, its value kept as max
    assert hist.percentile(50) == pytest.approx(500, abs=1)
    assert hist.percentile(99) == pytest.approx(990, abs=2)
    assert hist.max == 50000.0 and hist.percentile(100) == 50000.0


def test_a_stop_request_ends_the_loop_at_the_next_cycle() -> None:
    from rtctl.core.loop import StopFlag

    flag = StopFlag()
    hw = EchoHardware(velocity=0.5)

    def request(k: int) -> None:
        if k == 4:
            flag.reason = "stopped by SIGINT"  # as the signal handler does, mid-cycle

    hw.on_read = request
    loop, _ = _loop(hw, stop_flag=flag)
    stats = loop.run(100)
    assert stats.cycles == 5 and len(hw.writes) == 5  # cycle 4 finishes; none starts after
    assert stats.interrupted and not stats.safe_stop
    assert stats.stop_reason == "stopped by SIGINT"


def test_commands_the_bus_refuses_are_tolerated_then_stop() -> None:
    hw = EchoHardware(velocity=0.5, refuse_writes={2, 5, 6, 7})
    loop, _ = _loop(hw, safety=SafetyConfig(max_lost_feedback=3))
    assert loop.run(20).stop_reason == "completed" and loop.stats.failed_writes == 4
    hw = EchoHardware(velocity=0.5, refuse_writes=set(range(3, 100)))
    loop, _ = _loop(hw, safety=SafetyConfig(max_lost_feedback=3))
    stats = loop.run(20)
    assert stats.safe_stop and stats.stop_reason == "command not sent for 4 cycles (limit 3)"
    assert len(hw.writes) == 7  # cycles 3, 4, 5 tolerated; the 4th refusal in a row stops it


def test_the_slew_limit_acts_and_says_so() -> None:
    hw = EchoHardware(velocity=0.0)
    loop, rows = _loop(hw, safety=SafetyConfig(slew_limit=10.0))  # 0.1 per 10 ms cycle
    loop.run(5)
    assert hw.writes == pytest.approx([0.1, 0.2, 0.3, 0.4, 0.5])  # PI asks for 2.0 and more
    limits = [e for e in rows.events if e[2] == "limit"]
    assert len(limits) == 1  # rate-limited warning


def test_cycles_held_at_the_output_limit_are_counted() -> None:
    """e = 2.1: u = 4.2 + 0.21·k crosses the limit 5 at k = 4, and is held there."""
    hw = EchoHardware(velocity=-1.1)
    loop, _ = _loop(hw)
    stats = loop.run(10)
    assert hw.writes[:4] == pytest.approx([4.2, 4.41, 4.62, 4.83])
    assert hw.writes[4:] == [5.0] * 6
    assert stats.saturated_cycles == 6


def test_tracking_counts_from_the_enabling_cycle_against_truth_and_measurement() -> None:
    """Three cycles disabled (not controlled: not counted), then enabled; the measured error
    is 0.5 throughout and the true one, from the backend's probe, 0.25."""
    hw = EchoHardware(velocity=0.5)
    hw.measurement.drive_state = DriveState.DISABLED

    def enable_at_3(k: int) -> None:
        hw.measurement.drive_state = DriveState.ENABLED if k >= 3 else DriveState.DISABLED

    hw.on_read = enable_at_3
    loop, _ = _loop(hw, true_velocity=lambda: 0.75)
    stats = loop.run(10)
    assert stats.enabled_cycles == 7
    assert stats.mse == pytest.approx(0.25) and stats.max_abs_error == pytest.approx(0.5)
    assert stats.true_mse == pytest.approx(0.0625)
    assert stats.max_abs_true_error == pytest.approx(0.25)
    loop, _ = _loop(EchoHardware(velocity=0.5))
    assert math.isnan(loop.run(3).true_mse)  # no probe (a rig): no truth, and it says so


class Listed:
    """A reference that plays a list, one value a cycle."""

    def __init__(self, values: list[float]) -> None:
        self.values = values
        self.k = 0

    def initial(self) -> float:
        return self.values[0]

    def next(self) -> float:
        value = self.values[self.k % len(self.values)]
        self.k += 1
        return value


def test_near_zero_tracking_counts_only_the_cycles_with_a_small_reference() -> None:
    """|reference| < NEAR_ZERO_RAD_S on three cycles of eight (the band's edge is out), with
    the measured velocity 0 and the true one 0.001: both figures in closed form."""
    values = [0.005, -0.009, 0.5, NEAR_ZERO_RAD_S, -NEAR_ZERO_RAD_S, 0.0, 2.0, -1.0]
    near = [v for v in values if abs(v) < NEAR_ZERO_RAD_S]
    assert len(near) == 3
    loop, _ = _loop(EchoHardware(velocity=0.0), true_velocity=lambda: 0.001)
    loop.reference = Listed(values)  # type: ignore[assignment]
    stats = loop.run(len(values))
    assert stats.near_zero_cycles == 3
    assert stats.near_zero_mse == pytest.approx(sum(v * v for v in near) / 3, rel=1e-12)
    assert stats.near_zero_true_mse == pytest.approx(
        sum((v - 0.001) ** 2 for v in near) / 3, rel=1e-12
    )
    assert stats.true_mse == pytest.approx(sum((v - 0.001) ** 2 for v in values) / 8, rel=1e-12)
    loop, _ = _loop(EchoHardware(velocity=0.0))
    loop.reference = Listed(values)  # type: ignore[assignment]
    assert math.isnan(loop.run(8).near_zero_true_mse)  # no truth on a rig
