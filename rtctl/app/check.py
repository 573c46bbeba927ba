"""`rtctl check`: the bring-up checklist, run before the first closed loop on a rig.

Each check is a line, PASS / FAIL / SKIP, with the figure it measured and, on FAIL, what to
look at. They run in order through the same driver and safety supervisor as `rtctl run`:

    bus         the bus opens (interface, channel, bitrate) and SYNCs are answered
    heartbeat   the servo's heartbeat arrives at the DBC's period
    protocol    the servo speaks the DBC's protocol version (its heartbeat says which)
    round trip  SYNC to feedback p50 / p99 over `check.observe_s`, and the bus load
    enable      the amplifier enables on request
    direction   a small positive command (check.command for check.duration_s, stopped early at
                check.max_velocity or check.max_travel) moves the encoder positive, and the
                velocity the drive reports agrees with the differenced position
    disable     the amplifier disables on request
    watchdog    with commands stopped, the drive's own watchdog faults it within
                check.watchdog_timeout_s
    fault clear the fault clears on request

A check that needs one before it that failed is skipped, saying which: nothing is driven
without a servo that answers, beats and speaks the protocol.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from rtctl.app import preflight, realtime
from rtctl.app.backends import open_backend
from rtctl.config import RunConfig
from rtctl.core.clocks import LoopClock
from rtctl.core.hal import Backend, BackendSinks, DriveState, Measurement, ServoHardware, Status
from rtctl.core.safety import Supervisor
from rtctl.protocol.busload import bus_load
from rtctl.protocol.codec import load_protocol

DISABLED, ENABLED, FAULT = DriveState.DISABLED, DriveState.ENABLED, DriveState.FAULT

PASS, FAIL, SKIP = "PASS", "FAIL", "SKIP"
LOST_SHARE = 0.01  # SYNCs unanswered in the listening window, at most


@dataclass
class CheckLine:
    name: str
    outcome: str
    figure: str
    hint: str = ""

    def text(self) -> str:
        line = f"{self.outcome}  {self.name:<12}{self.figure}"
        if self.hint:
            line += f"\n      {'':<12}look at: {self.hint}"
        return line


class _Stepper:
    """The hardware stepped at the config's rate on its clock: read, then write if asked."""

    def __init__(self, config: RunConfig, hw: ServoHardware, clock: LoopClock) -> None:
        self.hw = hw
        self.clock = clock
        self.period = config.period_s
        self.m: Measurement = hw.measurement
        self.k = 0
        self.t = 0.0
        self.supervisor = Supervisor(config.safety, 2.0 * math.pi / config.encoder.counts_per_rev)
        clock.restart()

    def step(self, command: float | None, supervise: bool = False) -> tuple[Status, str | None]:
        self.t = self.clock.wait_until(self.k * self.period)
        self.k += 1
        status = self.hw.read()
        reason = self.supervisor.check(self.t, status, self.m) if supervise else None
        if command is not None and reason is None:
            self.hw.write(command)
        return status, reason

    def until(
        self, done: Callable[[], bool], seconds: float, command: float | None
    ) -> float | None:
        """Step until `done()`; the time it took, or None if `seconds` passed first."""
        start = self.t
        for _ in range(max(1, math.ceil(seconds / self.period)) + 1):
            self.step(command)
            if done():
                return self.t - start
        return None


def run_checks(config: RunConfig) -> list[CheckLine]:
    preflight.check(config)
    lines: list[CheckLine] = []
    clock = realtime.make_clock(config)
    where = f"{config.can.interface} channel {config.can.channel} at {config.can.bitrate} bit/s"
    try:
        backend: Backend = open_backend(config, clock.now, BackendSinks())
    except Exception as exc:  # python-can raises its own, the OS its own: all are a FAIL here
        lines.append(
            CheckLine(
                "bus",
                FAIL,
                f"cannot open {where}: {type(exc).__name__}: {exc}",
                "the interface is up (ip link set can0 up type can bitrate ...), the channel "
                "name, and can.interface / can.channel / can.bitrate in the config",
            )
        )
        return (
            lines
            + _skipped(
                ("heartbeat", "protocol", "round trip", "enable", "direction", "disable"),
                "needs the bus",
            )
            + _skipped(("watchdog", "fault clear"), "needs the bus")
        )
    report, restore = realtime.apply_to_run(config, backend)
    lines.extend(CheckLine("realtime", "INFO", line) for line in report)
    try:
        _checks(config, backend, clock, where, lines)
    finally:
        restore()
        backend.close()  # disables the amplifier first
    return lines


def _timed(name: str, took: float | None, done: str, not_done: str, hint: str) -> CheckLine:
    """A check that waited for the amplifier to do something: PASS with how long it took
    (`done` followed by " N ms after ..."), or FAIL saying what did not happen."""
    if took is not None:
        return CheckLine(name, PASS, done.format(ms=f"{took * 1e3:.0f} ms"))
    return CheckLine(name, FAIL, not_done, hint)


def _skipped(names: tuple[str, ...], why: str) -> list[CheckLine]:
    return [CheckLine(name, SKIP, why) for name in names]


def _checks(
    config: RunConfig, backend: Backend, clock: LoopClock, where: str, lines: list[CheckLine]
) -> None:
    cfg = config.check
    protocol = load_protocol()
    hw = backend.hardware
    hw.configure()
    s = _Stepper(config, hw, clock)
    m = s.m
    # -- listen only: nothing is commanded ------------------------------------------------------
    cycles = max(2, round(cfg.observe_s * config.rate_hz))
    answered = 0
    round_trips: list[float] = []
    beats: list[float] = []
    for _ in range(cycles):
        status, _ = s.step(None)
        if status == Status.OK:
            answered += 1
            round_trips.append(m.sync_to_feedback_s)
        if m.heartbeat_t > 0.0 and (not beats or m.heartbeat_t != beats[-1]):
            beats.append(m.heartbeat_t)
    seconds = cycles * config.period_s
    bus_ok = answered > 0  # frames flow; how well is for the round trip to say
    lines.append(
        CheckLine(
            "bus",
            PASS if bus_ok else FAIL,
            f"opened {where}; {answered} of {cycles} SYNCs answered in {seconds:.2f} s",
            ""
            if bus_ok
            else "the servo's power and node id, termination (120 Ω at both ends), and that "
            "both ends use the same bitrate",
        )
    )
    period = protocol.heartbeat_period_s
    intervals = np.diff(beats)
    if not beats:
        beat_ok = False
        lines.append(
            CheckLine(
                "heartbeat",
                FAIL,
                f"no ServoHeartbeat in {seconds:.2f} s (the DBC says every {period * 1e3:g} ms)",
                "the servo's firmware (is its node started?) and the heartbeat id "
                f"0x{protocol.servo_heartbeat.frame_id:X}",
            )
        )
    else:
        typical = float(np.median(intervals)) if intervals.size else math.nan
        longest = float(intervals.max()) if intervals.size else math.nan
        beat_ok = intervals.size > 0 and abs(typical - period) <= 0.25 * period
        beat_ok = beat_ok and longest <= 2.5 * period
        lines.append(
            CheckLine(
                "heartbeat",
                PASS if beat_ok else FAIL,
                f"{len(beats)} in {seconds:.2f} s, every {typical * 1e3:.1f} ms (longest gap "
                f"{longest * 1e3:.1f} ms; the DBC says {period * 1e3:g} ms)",
                ""
                if beat_ok
                else "check.observe_s (a few periods at least) and the servo's "
                "heartbeat period against the DBC's GenMsgCycleTime",
            )
        )
    if not beats:
        lines.append(CheckLine("protocol", SKIP, "no heartbeat to read the version from"))
        protocol_ok = False
    else:
        protocol_ok = m.servo_protocol == protocol.version
        lines.append(
            CheckLine(
                "protocol",
                PASS if protocol_ok else FAIL,
                f"the servo speaks rtctl-testbed-{m.servo_protocol}; the DBC is "
                f"rtctl-testbed-{protocol.version}",
                ""
                if protocol_ok
                else "the servo's firmware and config/testbed.dbc must be "
                "the same version: update the one that is behind",
            )
        )
    load = bus_load(config.rate_hz, config.can.bitrate, protocol)
    if round_trips:
        trip = np.array(round_trips) * 1e6
        p50, p99 = float(np.percentile(trip, 50)), float(np.percentile(trip, 99))
        limit = config.can.feedback_timeout_s * 1e6
        lost = cycles - answered
        trip_ok = p99 < limit and lost <= LOST_SHARE * cycles
        lines.append(
            CheckLine(
                "round trip",
                PASS if trip_ok else FAIL,
                f"SYNC to feedback p50 {p50:.0f} / p99 {p99:.0f} µs (timeout {limit:.0f} µs), "
                f"{lost} of {cycles} unanswered; "
                f"bus load {100 * load.nominal:.1f} % nominal, {100 * load.worst_case:.1f} % "
                f"worst case at {config.rate_hz:g} Hz",
                ""
                if trip_ok
                else "the servo's answer time, other traffic on the bus, the real-time "
                "settings (realtime.*) and can.feedback_timeout_s",
            )
        )
    else:
        lines.append(CheckLine("round trip", SKIP, "no SYNC was answered"))
    motion = [("bus", bus_ok), ("heartbeat", beat_ok), ("protocol", protocol_ok)]
    missing = [name for name, ok in motion if not ok]
    if missing:
        why = f"not driving a servo that failed {', '.join(missing)}"
        lines.extend(_skipped(("enable", "direction", "disable", "watchdog", "fault clear"), why))
        return
    # -- the amplifier ----------------------------------------------------------------------------
    enable_s = config.safety.enable_timeout_s
    if m.drive_state == FAULT:
        hw.request_fault_reset()
        hw.activate()
        s.until(lambda: m.drive_state != FAULT, enable_s, 0.0)
    hw.activate()
    took = s.until(lambda: m.drive_state == ENABLED, enable_s, 0.0)
    enabled = took is not None
    lines.append(
        _timed(
            "enable",
            took,
            "enabled {ms} after the request",
            f"not enabled within {enable_s:g} s (state {m.drive_state.name.lower()}, fault "
            f"{hw.describe_fault(m.fault_code)})",
            "the amplifier's enable input and interlocks (e-stop), and safety.enable_timeout_s",
        )
    )
    if enabled:
        lines.append(_direction(config, s))
    else:
        lines.append(CheckLine("direction", SKIP, "the amplifier did not enable"))
    hw.deactivate()
    took = s.until(lambda: m.drive_state == DISABLED, enable_s, None)
    lines.append(
        _timed(
            "disable",
            took,
            "disabled {ms} after the request",
            f"still {m.drive_state.name.lower()} {enable_s:g} s after the request",
            "the amplifier's enable handling: it must drop its output on a command with "
            "Enable cleared",
        )
    )
    lines.extend(_watchdog(config, s))
    hw.deactivate()
    s.step(None)


def _direction(config: RunConfig, s: _Stepper) -> CheckLine:
    cfg = config.check
    m = s.m
    start_counts, start_t = m.counts, s.t
    reported: list[float] = []
    stopped = ""
    for _ in range(max(1, round(cfg.duration_s * config.rate_hz))):
        status, reason = s.step(cfg.command, supervise=True)
        if reason is not None:
            stopped = f"safety stop: {reason}"
            break
        if status == Status.OK:
            reported.append(m.velocity)
        travel = (m.counts - start_counts) * 2.0 * math.pi / config.encoder.counts_per_rev
        if abs(m.velocity) > cfg.max_velocity:
            stopped = f"stopped at |velocity| {abs(m.velocity):.3g} > {cfg.max_velocity:g} rad/s"
            break
        if abs(travel) > cfg.max_travel:
            stopped = f"stopped at |travel| {abs(travel):.3g} > {cfg.max_travel:g} rad"
            break
    moved = m.counts - start_counts
    elapsed = s.t - start_t
    for _ in range(round(0.05 * config.rate_hz)):  # let the command back to zero
        s.step(0.0)
    rad = moved * 2.0 * math.pi / config.encoder.counts_per_rev
    differenced = rad / elapsed if elapsed > 0 else math.nan
    mean_reported = float(np.mean(reported)) if reported else math.nan
    # the drive's velocity against the position: within 25 % or two counts over the run
    tolerance = 0.25 * abs(differenced) + 2 * 2.0 * math.pi / config.encoder.counts_per_rev / max(
        elapsed, config.period_s
    )
    agrees = abs(mean_reported - differenced) <= tolerance
    figure = (
        f"{cfg.command:+g} for {elapsed:.2f} s: {moved:+d} counts ({rad:+.4g} rad); velocity "
        f"{mean_reported:+.3g} rad/s reported, {differenced:+.3g} differenced"
    )
    if stopped and not stopped.startswith("stopped at"):
        return CheckLine("direction", FAIL, f"{figure}; {stopped}", "the safety limits")
    if stopped:
        figure += f" ({stopped})"
    if moved < cfg.min_counts:
        if moved <= -cfg.min_counts:
            hint = (
                "the encoder counts down for a positive command: the motor leads or the "
                "encoder's A/B channels are swapped (fix one, not both)"
            )
        else:
            hint = (
                f"it moved less than check.min_counts ({cfg.min_counts}): friction beyond "
                "check.command, a brake, the amplifier's output stage, the encoder's wiring"
            )
        return CheckLine("direction", FAIL, figure, hint)
    if not agrees:
        return CheckLine(
            "direction",
            FAIL,
            figure,
            "the drive's velocity scaling and sign against its counts per revolution "
            "(encoder.counts_per_rev)",
        )
    return CheckLine("direction", PASS, figure)


def _watchdog(config: RunConfig, s: _Stepper) -> list[CheckLine]:
    cfg = config.check
    m = s.m
    hw = s.hw
    hw.activate()
    if s.until(lambda: m.drive_state == ENABLED, config.safety.enable_timeout_s, 0.0) is None:
        return _skipped(("watchdog", "fault clear"), "the amplifier did not enable again")
    s.step(0.0)
    # Commands stop; SYNC goes on, so the drive keeps answering and reports its state.
    allowed = cfg.watchdog_timeout_s + 2 * config.period_s
    took = s.until(lambda: m.drive_state == FAULT, 2.0 * cfg.watchdog_timeout_s + 0.1, None)
    tripped = took is not None and hw.is_watchdog_fault(m.fault_code)
    if took is None:
        line = CheckLine(
            "watchdog",
            FAIL,
            f"still {m.drive_state.name.lower()} "
            f"{2.0 * cfg.watchdog_timeout_s + 0.1:.3g} s after the last command (expected a "
            f"fault within {cfg.watchdog_timeout_s * 1e3:g} ms)",
            "the drive's command watchdog setting; without it a stalled controller leaves "
            "the last command applied",
        )
        return [line, CheckLine("fault clear", SKIP, "the watchdog raised no fault to clear")]
    ok = tripped and took <= allowed
    line = CheckLine(
        "watchdog",
        PASS if ok else FAIL,
        f"commands stopped: faulted ({hw.describe_fault(m.fault_code)}) after "
        f"{took * 1e3:.0f} ms (check.watchdog_timeout_s {cfg.watchdog_timeout_s * 1e3:g} ms)",
        "" if ok else "the drive's command watchdog timeout against check.watchdog_timeout_s",
    )
    hw.request_fault_reset()
    cleared = s.until(lambda: m.drive_state != FAULT, config.safety.enable_timeout_s, 0.0)
    clear = _timed(
        "fault clear",
        cleared,
        "cleared {ms} after FaultReset",
        f"still faulted {config.safety.enable_timeout_s:g} s after FaultReset",
        "the drive's fault reset (FaultReset with Enable cleared) and what else holds the fault",
    )
    return [line, clear]
