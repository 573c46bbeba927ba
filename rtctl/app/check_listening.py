"""The checks of `rtctl check` made while listening, nothing commanded: SYNCs answered, the
drive's heartbeat, what it reported on its own (EMCY, faults), the round trip and bus load.
Protocol-free: what differs between protocols the hardware says (`hw.supervision`)."""

from __future__ import annotations

import math

import numpy as np

from rtctl.app.checklist import FAIL, PASS, SKIP, Session, Verdict
from rtctl.core.hal import DriveState, Status
from rtctl.protocol.busload import bus_load, traffic_of

LOST_SHARE = 0.01  # SYNCs unanswered in the listening window, at most


def bus(session: Session) -> Verdict:
    """Listen for check.observe_s: SYNCs answered, round trips and heartbeats, for the checks
    after this one (`session.seen`)."""
    config, s, m = session.config, session.stepper, session.m
    cycles = max(2, round(config.check.observe_s * config.rate_hz))
    answered = 0
    round_trips: list[float] = []
    beats: list[float] = []
    session.seen["events from"] = len(session.events)
    session.seen["from"] = s.t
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
    session.seen["events to"] = len(session.events)
    session.seen["to"] = s.t
    session.seen["state"], session.seen["fault code"] = m.drive_state, m.fault_code
    ok = answered > 0  # frames flow; how well is for the round trip to say
    return Verdict(
        PASS if ok else FAIL,
        f"opened {session.where}; {answered} of {cycles} SYNCs answered in {seconds:.2f} s",
        ""
        if ok
        else "the drive's power and node id, termination (120 Ω at both ends), and that "
        "both ends use the same bitrate",
    )


def heartbeat(session: Session) -> Verdict:
    sup = session.hw.supervision
    beats: list[float] = session.seen["beats"]  # type: ignore[assignment]
    seconds: float = session.seen["seconds"]  # type: ignore[assignment]
    if sup is None or not sup.heartbeat_s:
        return Verdict(FAIL, "the drive was set up to send no heartbeat", "its heartbeat producer")
    period = sup.heartbeat_s
    said = f"{sup.heartbeat_from} {period * 1e3:g} ms"
    if not beats:
        return Verdict(
            FAIL,
            f"no heartbeat in {seconds:.2f} s ({said})",
            f"the drive's firmware (is its node started?) and {sup.heartbeat_setting}",
        )
    intervals = np.diff(beats)
    typical = float(np.median(intervals)) if intervals.size else math.nan
    # the silence after the last beat counts: a heartbeat that stops is a gap that never ends
    end: float = session.seen["to"]  # type: ignore[assignment]
    longest = max(float(intervals.max()) if intervals.size else 0.0, end - beats[-1])
    ok = intervals.size > 0 and abs(typical - period) <= 0.25 * period
    ok = ok and longest <= 2.5 * period
    return Verdict(
        PASS if ok else FAIL,
        f"{len(beats)} in {seconds:.2f} s, every {typical * 1e3:.1f} ms (longest gap "
        f"{longest * 1e3:.1f} ms; {said})",
        "" if ok else f"check.observe_s (a few periods at least) and {sup.heartbeat_setting}",
    )


def emergency(session: Session) -> Verdict:
    """What the drive reported on its own while listening: an EMCY (decoded), a reset, a fault
    in its statusword. Any error is a FAIL: nothing is driven on top of it."""
    start: int = session.seen["events from"]  # type: ignore[assignment]
    end: int = session.seen["events to"]  # type: ignore[assignment]
    state: DriveState = session.seen["state"]  # type: ignore[assignment]
    code: int = session.seen["fault code"]  # type: ignore[assignment]
    errors = [e for e in session.events[start:end] if e.level == "error"]
    seconds: float = session.seen["seconds"]  # type: ignore[assignment]
    if errors:
        first = errors[0]
        more = f" (and {len(errors) - 1} more)" if len(errors) > 1 else ""
        return Verdict(
            FAIL,
            f"{first.kind} at {first.t:.3f} s: {first.message}{more}",
            "the drive's manual for that error, its supply and wiring; clear it on the drive "
            "before a run",
        )
    if state == DriveState.FAULT:
        return Verdict(
            FAIL,
            f"the drive reports a fault: {session.hw.describe_fault(code)}",
            "the drive's manual for that error code; its fault history",
        )
    warnings = [e for e in session.events[start:end] if e.level == "warning"]
    told = f", {len(warnings)} warnings: {warnings[0].message}" if warnings else ""
    return Verdict(PASS, f"no EMCY, no fault in {seconds:.2f} s{told}")


def round_trip(session: Session) -> Verdict:
    config = session.config
    cycles: int = session.seen["cycles"]  # type: ignore[assignment]
    answered: int = session.seen["answered"]  # type: ignore[assignment]
    if not session.seen["trips"]:
        return Verdict(SKIP, "no SYNC was answered")
    load = bus_load(config.rate_hz, config.can.bitrate, traffic_of(config))
    trip = np.array(session.seen["trips"]) * 1e6
    p50, p99 = float(np.percentile(trip, 50)), float(np.percentile(trip, 99))
    limit = config.can.feedback_timeout_s * 1e6
    lost = cycles - answered
    ok = p99 < limit and lost <= LOST_SHARE * cycles
    answer = "last TPDO" if config.protocol == "cia402" else "feedback"
    return Verdict(
        PASS if ok else FAIL,
        f"SYNC to {answer} p50 {p50:.0f} / p99 {p99:.0f} µs (timeout {limit:.0f} µs), "
        f"{lost} of {cycles} unanswered; "
        f"bus load {100 * load.nominal:.1f} % nominal, {100 * load.worst_case:.1f} % "
        f"worst case at {config.rate_hz:g} Hz",
        ""
        if ok
        else "the drive's answer time, other traffic on the bus, the real-time "
        "settings (realtime.*) and can.feedback_timeout_s",
    )
