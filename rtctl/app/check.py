"""`rtctl check`: the bring-up checklist, run before the first closed loop on a rig.

Each check is a line, PASS / FAIL / SKIP, with the figure it measured and, on FAIL, what to
look at. They run in order (a table per protocol, at the end: each check with what it measures
and what it needs) through the same driver and safety supervisor as `rtctl run`; a check whose
needs failed is skipped, saying which: nothing is driven without a drive that answers, beats
and speaks the protocol. The checks themselves: rtctl.app.check_listening (nothing commanded)
and rtctl.app.check_driving (the amplifier driven); here, the protocols' own lines.
"""

from __future__ import annotations

from rtctl.app import check_driving as driving
from rtctl.app import check_listening as listening
from rtctl.app.checklist import (
    FAIL,
    PASS,
    SKIP,
    Check,
    CheckLine,
    Needs,
    Session,
    Verdict,
    run_table,
)
from rtctl.config import RunConfig
from rtctl.protocol.codec import load_protocol

__all__ = ["FAIL", "PASS", "SKIP", "CheckLine", "run_checks"]


# -- the testbed protocol's own ------------------------------------------------------------------
def _protocol(session: Session) -> Verdict:
    if not session.seen["beats"]:
        return Verdict(SKIP, "no heartbeat to read the version from")
    protocol = load_protocol()
    heard = session.m.servo_protocol
    ok = heard == protocol.version
    return Verdict(
        PASS if ok else FAIL,
        f"the servo speaks rtctl-testbed-{heard}; the DBC is rtctl-testbed-{protocol.version}",
        ""
        if ok
        else "the servo's firmware and config/testbed.dbc must be "
        "the same version: update the one that is behind",
    )


# -- a bring-up's lines (CiA 402's: the driver reports them, rtctl.core.hal.BringUpStep) ---------
def _bringup_line(name: str) -> Check:
    def line(session: Session) -> Verdict:
        for step in session.hw.bringup_steps:
            if step.line == name:
                return Verdict(PASS if step.ok else FAIL, step.text, step.hint)
        failed = [s.line for s in session.hw.bringup_steps if not s.ok]
        return Verdict(SKIP, f"bring-up stopped at {', '.join(failed) or 'an earlier step'}")

    return Check(name, MEASURES[name], line)


MEASURES = {
    "dictionary": "the drive's EDS or DCF (cia402.eds) holding what cyclic synchronous torque "
    "needs; what it lacks is left out where it may be",
    "node": "the node answering SDO at cia402.node_id",
    "identity": "device type 0x1000 naming CiA 402, and the identity 0x1018",
    "modes": "cyclic synchronous torque among the supported modes (0x6502), and taken (0x6061)",
    "mapping": "the RPDO and TPDOs mapped, synchronous, and read back as written",
    "bring-up": "the rest of the SDO set-up (periods, heartbeats, torque scale), NMT start, "
    "and what it all cost the bus",
}

# -- the tables ----------------------------------------------------------------------------------
BUS = Check("bus", "SYNCs answered while listening for check.observe_s", listening.bus)
HEARTBEAT = Check(
    "heartbeat", "the drive's heartbeat against its configured period", listening.heartbeat
)
ROUND_TRIP = Check(
    "round trip",
    "SYNC to the cycle's last answer p50 / p99, unanswered SYNCs, and the bus load",
    listening.round_trip,
    (Needs((BUS,), "no SYNC was answered"),),
)


def _driving(servo: Needs, watchdog_measures: str) -> tuple[Check, ...]:
    """The checks that drive the amplifier, each needing `servo` (and direction an enable)."""
    enable = Check(
        "enable", "the drive enabling on request, its states walked", driving.enable, (servo,)
    )
    return (
        enable,
        Check(
            "direction",
            "a small positive command (check.command for check.duration_s, stopped early at "
            "check.max_velocity or check.max_travel) moving the encoder positive, the drive's "
            "velocity agreeing with the differenced position",
            driving.direction,
            (servo, Needs((enable,), "the amplifier did not enable")),
        ),
        Check("disable", "the amplifier disabling on request", driving.disable, (servo,)),
        Check("watchdog", watchdog_measures, driving.watchdog, (servo,)),
        Check("fault clear", "the fault clearing on request", driving.fault_clear, (servo,)),
    )


PROTOCOL = Check("protocol", "the protocol version the servo's heartbeat announces", _protocol)
TESTBED = (
    BUS,
    HEARTBEAT,
    PROTOCOL,
    ROUND_TRIP,
    *_driving(
        Needs((BUS, HEARTBEAT, PROTOCOL), "not driving a servo that failed {names}"),
        "with commands stopped, the drive's own watchdog faulting it within "
        "check.watchdog_timeout_s",
    ),
)

BRINGUP = tuple(_bringup_line(name) for name in MEASURES)
UP = Needs(BRINGUP, "needs the bring-up: {names} did not pass")
CIA402_BUS = Check(BUS.name, BUS.measures, BUS.run, (UP,))
EMERGENCY = Check(
    "emergency",
    "no EMCY, reset or fault from the drive while listening (an EMCY decoded: code, register, "
    "what it means)",
    listening.emergency,
    (UP,),
)
# A drive that reset itself has lost its heartbeat set-up with the rest: not judged then.
CIA402_HEARTBEAT = Check(
    HEARTBEAT.name,
    HEARTBEAT.measures,
    HEARTBEAT.run,
    (UP, Needs((EMERGENCY,), "not judged: the drive reported an error while listening")),
)
CIA402 = (
    *BRINGUP,
    CIA402_BUS,
    EMERGENCY,
    CIA402_HEARTBEAT,
    Check(ROUND_TRIP.name, ROUND_TRIP.measures, ROUND_TRIP.run, (UP, *ROUND_TRIP.needs)),
    *_driving(
        Needs(
            (*BRINGUP, CIA402_BUS, CIA402_HEARTBEAT, EMERGENCY),
            "not driving a drive that failed {names}",
        ),
        "with commands and the controller's heartbeat stopped, the drive's heartbeat consumer "
        "(0x1016) faulting it within cia402.heartbeat_consumer_ms, its EMCY decoded",
    ),
)
TABLES = {"testbed": TESTBED, "cia402": CIA402}


def _leave_disabled(session: Session) -> None:
    session.hw.deactivate()
    session.stepper.step(None)


def run_checks(config: RunConfig) -> list[CheckLine]:
    return run_table(config, TABLES[config.protocol], _leave_disabled)
