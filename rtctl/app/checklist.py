"""The machinery of `rtctl check`: a checklist is a table of checks, each with what it needs
before it and what it measures, run in order against the hardware stepped at the run's rate.

A check whose needs are not met is skipped, saying which: nothing is driven without a servo
that answers. The checks themselves are rtctl.app.check's.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

from rtctl.app import preflight, realtime
from rtctl.app.backends import open_backend
from rtctl.config import RunConfig
from rtctl.core.clocks import LoopClock
from rtctl.core.hal import Backend, BackendSinks, Measurement, ServoHardware, Status
from rtctl.core.safety import Supervisor
from rtctl.errors import HardwareError

PASS, FAIL, SKIP, INFO = "PASS", "FAIL", "SKIP", "INFO"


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


@dataclass(frozen=True)
class Verdict:
    """What a check found: PASS / FAIL / SKIP, the figure it measured, and on FAIL what to
    look at. The table names it (CheckLine)."""

    outcome: str
    figure: str
    hint: str = ""


@dataclass(frozen=True)
class Event:
    """One event the backend reported (an EMCY decoded, a bring-up step, a drive warning)."""

    t: float
    level: str
    kind: str
    message: str


class Stepper:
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


@dataclass
class Session:
    """What the checks share: the config, the hardware, its stepper, each check's line so far,
    and what one check measured for those after it (`seen`)."""

    config: RunConfig
    hw: ServoHardware
    stepper: Stepper
    where: str  # the bus, in words
    lines: dict[str, CheckLine] = field(default_factory=dict)
    seen: dict[str, object] = field(default_factory=dict)
    events: list[Event] = field(default_factory=list)  # what the backend reported, in order
    bringup_error: str | None = None  # why configure failed (its lines say where)

    @property
    def m(self) -> Measurement:
        return self.hw.measurement


@dataclass(frozen=True)
class Check:
    """One line of the checklist: `run` measures `measures` and returns the line (PASS / FAIL,
    or SKIP when what it needs is a measurement an earlier check did not get)."""

    name: str
    measures: str
    run: Callable[[Session], Verdict]
    needs: tuple[Needs, ...] = ()


@dataclass(frozen=True)
class Needs:
    """Checks that must have passed before a check runs; `unmet` is the SKIP's reason, with
    {names} the ones that did not pass."""

    checks: tuple[Check, ...]
    unmet: str

    def missing(self, session: Session) -> list[str]:
        return [c.name for c in self.checks if _outcome(session, c) != PASS]


def _outcome(session: Session, check: Check) -> str:
    line = session.lines.get(check.name)
    return line.outcome if line is not None else SKIP


def run_table(
    config: RunConfig,
    table: tuple[Check, ...],
    epilogue: Callable[[Session], None] = lambda session: None,
) -> list[CheckLine]:
    """The table's checks in order, on the configured backend, under the run's real-time
    settings; the backend closed (the amplifier disabled first) however they end."""
    preflight.check(config)
    clock = realtime.make_clock(config)
    where = f"{config.can.interface} channel {config.can.channel} at {config.can.bitrate} bit/s"
    events: list[Event] = []
    sinks = BackendSinks(
        events=lambda t, level, kind, text: events.append(Event(t, level, kind, text))
    )
    try:
        backend: Backend = open_backend(config, clock.now, sinks)
    except Exception as exc:  # python-can raises its own, the OS its own: all are a FAIL here
        first, rest = table[0], table[1:]
        return [
            CheckLine(
                first.name,
                FAIL,
                f"cannot open {where}: {type(exc).__name__}: {exc}",
                "the interface is up (ip link set can0 up type can bitrate ...), the channel "
                "name, and can.interface / can.channel / can.bitrate in the config",
            ),
            *(CheckLine(c.name, SKIP, "needs the bus") for c in rest),
        ]
    report, restore = realtime.apply_to_run(config, backend)
    lines = [CheckLine("realtime", INFO, line) for line in report]
    try:
        hw = backend.hardware
        error = None
        try:
            hw.configure()
        except HardwareError as exc:
            if not hw.bringup_steps:
                raise  # a protocol with no bring-up lines to say where
            error = str(exc)
        session = Session(config, hw, Stepper(config, hw, clock), where, events=events)
        session.bringup_error = error
        for check in table:
            session.lines[check.name] = _run_one(session, check)
        if error is None:
            epilogue(session)
    finally:
        restore()
        backend.close()  # disables the amplifier first
    return lines + list(session.lines.values())


def _run_one(session: Session, check: Check) -> CheckLine:
    for needs in check.needs:
        missing = needs.missing(session)
        if missing:
            return CheckLine(check.name, SKIP, needs.unmet.format(names=", ".join(missing)))
    verdict = check.run(session)
    return CheckLine(check.name, verdict.outcome, verdict.figure, verdict.hint)


def timed(took: float | None, done: str, not_done: str, hint: str) -> Verdict:
    """A check that waited for the amplifier to do something: PASS with how long it took
    (`done` with {ms}), or FAIL saying what did not happen."""
    if took is not None:
        return Verdict(PASS, done.format(ms=f"{took * 1e3:.0f} ms"))
    return Verdict(FAIL, not_done, hint)
