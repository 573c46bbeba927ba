"""`rtctl check`: the bring-up checklist, run before the first closed loop on a rig.

Each check is a line, PASS / FAIL / SKIP, with the figure it measured and, on FAIL, what to
look at. They run in order (CHECKS, at the end: each with what it measures and what it needs)
through the same driver and safety supervisor as `rtctl run`; a check whose needs failed is
skipped, saying which: nothing is driven without a servo that answers, beats and speaks the
protocol.
"""

from __future__ import annotations

import math

import numpy as np

from rtctl.app.checklist import (
    FAIL,
    PASS,
    SKIP,
    Check,
    CheckLine,
    Needs,
    Session,
    run_table,
    timed,
)
from rtctl.config import RunConfig
from rtctl.core.hal import DriveState, Status
from rtctl.protocol.busload import bus_load, traffic_of
from rtctl.protocol.codec import load_protocol

__all__ = ["FAIL", "PASS", "SKIP", "CheckLine", "run_checks"]

DISABLED, ENABLED, FAULT = DriveState.DISABLED, DriveState.ENABLED, DriveState.FAULT
LOST_SHARE = 0.01  # SYNCs unanswered in the listening window, at most


# -- listening: nothing is commanded ---------------------------------------------------------------
def _bus(session: Session) -> CheckLine:
    """Listen for check.observe_s: SYNCs answered, round trips and heartbeats, for the checks
    after this one (`session.seen`)."""
    config, s, m = session.config, session.stepper, session.m
    cycles = max(2, round(config.check.observe_s * config.rate_hz))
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
    session.seen.update(cycles=cycles, answered=answered, trips=round_trips, beats=beats)
    session.seen["seconds"] = seconds
    ok = answered > 0  # frames flow; how well is for the round trip to say
    return CheckLine(
        BUS.name,
        PASS if ok else FAIL,
        f"opened {session.where}; {answered} of {cycles} SYNCs answered in {seconds:.2f} s",
        ""
        if ok
        else "the servo's power and node id, termination (120 Ω at both ends), and that "
        "both ends use the same bitrate",
    )


def _heartbeat(session: Session) -> CheckLine:
    protocol = load_protocol()
    beats: list[float] = session.seen["beats"]  # type: ignore[assignment]
    seconds: float = session.seen["seconds"]  # type: ignore[assignment]
    period = protocol.heartbeat_period_s
    if not beats:
        return CheckLine(
            HEARTBEAT.name,
            FAIL,
            f"no ServoHeartbeat in {seconds:.2f} s (the DBC says every {period * 1e3:g} ms)",
            "the servo's firmware (is its node started?) and the heartbeat id "
            f"0x{protocol.servo_heartbeat.frame_id:X}",
        )
    intervals = np.diff(beats)
    typical = float(np.median(intervals)) if intervals.size else math.nan
    longest = float(intervals.max()) if intervals.size else math.nan
    ok = intervals.size > 0 and abs(typical - period) <= 0.25 * period
    ok = ok and longest <= 2.5 * period
    return CheckLine(
        HEARTBEAT.name,
        PASS if ok else FAIL,
        f"{len(beats)} in {seconds:.2f} s, every {typical * 1e3:.1f} ms (longest gap "
        f"{longest * 1e3:.1f} ms; the DBC says {period * 1e3:g} ms)",
        ""
        if ok
        else "check.observe_s (a few periods at least) and the servo's "
        "heartbeat period against the DBC's GenMsgCycleTime",
    )


def _protocol(session: Session) -> CheckLine:
    if not session.seen["beats"]:
        return CheckLine(PROTOCOL.name, SKIP, "no heartbeat to read the version from")
    protocol = load_protocol()
    heard = session.m.servo_protocol
    ok = heard == protocol.version
    return CheckLine(
        PROTOCOL.name,
        PASS if ok else FAIL,
        f"the servo speaks rtctl-testbed-{heard}; the DBC is rtctl-testbed-{protocol.version}",
        ""
        if ok
        else "the servo's firmware and config/testbed.dbc must be "
        "the same version: update the one that is behind",
    )


def _round_trip(session: Session) -> CheckLine:
    config = session.config
    cycles: int = session.seen["cycles"]  # type: ignore[assignment]
    answered: int = session.seen["answered"]  # type: ignore[assignment]
    load = bus_load(config.rate_hz, config.can.bitrate, traffic_of(config))
    trip = np.array(session.seen["trips"]) * 1e6
    p50, p99 = float(np.percentile(trip, 50)), float(np.percentile(trip, 99))
    limit = config.can.feedback_timeout_s * 1e6
    lost = cycles - answered
    ok = p99 < limit and lost <= LOST_SHARE * cycles
    return CheckLine(
        ROUND_TRIP.name,
        PASS if ok else FAIL,
        f"SYNC to feedback p50 {p50:.0f} / p99 {p99:.0f} µs (timeout {limit:.0f} µs), "
        f"{lost} of {cycles} unanswered; "
        f"bus load {100 * load.nominal:.1f} % nominal, {100 * load.worst_case:.1f} % "
        f"worst case at {config.rate_hz:g} Hz",
        ""
        if ok
        else "the servo's answer time, other traffic on the bus, the real-time "
        "settings (realtime.*) and can.feedback_timeout_s",
    )


# -- the amplifier ------------------------------------------------------------------------------
def _enable(session: Session) -> CheckLine:
    hw, s, m = session.hw, session.stepper, session.m
    enable_s = session.config.safety.enable_timeout_s
    if m.drive_state == FAULT:
        hw.request_fault_reset()
        hw.activate()
        s.until(lambda: m.drive_state != FAULT, enable_s, 0.0)
    hw.activate()
    took = s.until(lambda: m.drive_state == ENABLED, enable_s, 0.0)
    return timed(
        ENABLE.name,
        took,
        "enabled {ms} after the request",
        f"not enabled within {enable_s:g} s (state {m.drive_state.name.lower()}, fault "
        f"{hw.describe_fault(m.fault_code)})",
        "the amplifier's enable input and interlocks (e-stop), and safety.enable_timeout_s",
    )


def _disable(session: Session) -> CheckLine:
    s, m = session.stepper, session.m
    enable_s = session.config.safety.enable_timeout_s
    session.hw.deactivate()
    took = s.until(lambda: m.drive_state == DISABLED, enable_s, None)
    return timed(
        DISABLE.name,
        took,
        "disabled {ms} after the request",
        f"still {m.drive_state.name.lower()} {enable_s:g} s after the request",
        "the amplifier's enable handling: it must drop its output on a command with Enable cleared",
    )


def _direction(session: Session) -> CheckLine:
    config, s, m = session.config, session.stepper, session.m
    cfg = config.check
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
        return CheckLine(DIRECTION.name, FAIL, f"{figure}; {stopped}", "the safety limits")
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
        return CheckLine(DIRECTION.name, FAIL, figure, hint)
    if not agrees:
        return CheckLine(
            DIRECTION.name,
            FAIL,
            figure,
            "the drive's velocity scaling and sign against its counts per revolution "
            "(encoder.counts_per_rev)",
        )
    return CheckLine(DIRECTION.name, PASS, figure)


def _watchdog(session: Session) -> CheckLine:
    """Commands stop while SYNC goes on (the drive keeps answering and reporting its state):
    the drive's own watchdog must fault it in time. Tells the fault clear whether there is a
    fault to clear (`seen["no fault"]`: why not)."""
    config, hw, s, m = session.config, session.hw, session.stepper, session.m
    cfg = config.check
    hw.activate()
    if s.until(lambda: m.drive_state == ENABLED, config.safety.enable_timeout_s, 0.0) is None:
        session.seen["no fault"] = "the amplifier did not enable again"
        return CheckLine(WATCHDOG.name, SKIP, "the amplifier did not enable again")
    s.step(0.0)
    allowed = cfg.watchdog_timeout_s + 2 * config.period_s
    waited = 2.0 * cfg.watchdog_timeout_s + 0.1
    took = s.until(lambda: m.drive_state == FAULT, waited, None)
    if took is None:
        session.seen["no fault"] = "the watchdog raised no fault to clear"
        return CheckLine(
            WATCHDOG.name,
            FAIL,
            f"still {m.drive_state.name.lower()} {waited:.3g} s after the last command (expected "
            f"a fault within {cfg.watchdog_timeout_s * 1e3:g} ms)",
            "the drive's command watchdog setting; without it a stalled controller leaves "
            "the last command applied",
        )
    ok = hw.is_watchdog_fault(m.fault_code) and took <= allowed
    return CheckLine(
        WATCHDOG.name,
        PASS if ok else FAIL,
        f"commands stopped: faulted ({hw.describe_fault(m.fault_code)}) after "
        f"{took * 1e3:.0f} ms (check.watchdog_timeout_s {cfg.watchdog_timeout_s * 1e3:g} ms)",
        "" if ok else "the drive's command watchdog timeout against check.watchdog_timeout_s",
    )


def _fault_clear(session: Session) -> CheckLine:
    if "no fault" in session.seen:
        return CheckLine(FAULT_CLEAR.name, SKIP, str(session.seen["no fault"]))
    s, m = session.stepper, session.m
    enable_s = session.config.safety.enable_timeout_s
    session.hw.request_fault_reset()
    cleared = s.until(lambda: m.drive_state != FAULT, enable_s, 0.0)
    return timed(
        FAULT_CLEAR.name,
        cleared,
        "cleared {ms} after FaultReset",
        f"still faulted {enable_s:g} s after FaultReset",
        "the drive's fault reset (FaultReset with Enable cleared) and what else holds the fault",
    )


def _leave_disabled(session: Session) -> None:
    session.hw.deactivate()
    session.stepper.step(None)


BUS = Check("bus", "SYNCs answered while listening for check.observe_s", _bus)
HEARTBEAT = Check("heartbeat", "the servo's heartbeat against the DBC's period", _heartbeat)
PROTOCOL = Check("protocol", "the protocol version the servo's heartbeat announces", _protocol)
ROUND_TRIP = Check(
    "round trip",
    "SYNC to feedback p50 / p99, unanswered SYNCs, and the bus load",
    _round_trip,
    (Needs((BUS,), "no SYNC was answered"),),
)
# Nothing is driven without a servo that answers, beats and speaks the protocol.
SERVO = Needs((BUS, HEARTBEAT, PROTOCOL), "not driving a servo that failed {names}")
ENABLE = Check("enable", "the amplifier enabling on request", _enable, (SERVO,))
DIRECTION = Check(
    "direction",
    "a small positive command (check.command for check.duration_s, stopped early at "
    "check.max_velocity or check.max_travel) moving the encoder positive, the drive's velocity "
    "agreeing with the differenced position",
    _direction,
    (SERVO, Needs((ENABLE,), "the amplifier did not enable")),
)
DISABLE = Check("disable", "the amplifier disabling on request", _disable, (SERVO,))
WATCHDOG = Check(
    "watchdog",
    "with commands stopped, the drive's own watchdog faulting it within check.watchdog_timeout_s",
    _watchdog,
    (SERVO,),
)
FAULT_CLEAR = Check("fault clear", "the fault clearing on request", _fault_clear, (SERVO,))
CHECKS = (BUS, HEARTBEAT, PROTOCOL, ROUND_TRIP, ENABLE, DIRECTION, DISABLE, WATCHDOG, FAULT_CLEAR)


def run_checks(config: RunConfig) -> list[CheckLine]:
    return run_table(config, CHECKS, _leave_disabled)
