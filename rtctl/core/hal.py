"""The hardware abstraction the loop drives, and the registry of backends that provide it.

Lifecycle as in ros2_control: configure → activate → (read / write)* → deactivate → shutdown.
Inactive hardware can be read but refuses commands. read and write return a Status rather than
raising, so a lost frame sends the loop to its safe path instead of unwinding the hot path.
Backends are named and imported on demand by rtctl.app.backends, the composition root.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import IntEnum, IntFlag
from typing import Any, Protocol, TypeVar

from mypy_extensions import mypyc_attr

from rtctl.errors import HardwareError


class DriveState(IntEnum):
    """A drive's state as the loop, the amplifier handshake and the safety supervisor see it.
    Each driver maps its protocol onto it (the testbed DBC's amplifier state, CiA 402's
    statusword); the drive's own fault code travels beside it as data (`fault_code`), named by
    the hardware's `describe_fault`."""

    DISABLED = 0  # no output, and not on the way to it
    ENABLING = 1  # on the way to enabled (CiA 402: ready to switch on, switched on)
    ENABLED = 2  # the output follows the commands
    FAULT = 3  # faulted (or in a state the driver does not know: treated as a fault)


class DriveWarning(IntFlag):
    """What a drive reports beside its state that the safety section may stop on (each driver
    maps its protocol's bits: CiA 402's statusword bits 11 and 13)."""

    NONE = 0
    INTERNAL_LIMIT = 1  # the drive limits what it was told (torque, current)
    FOLLOWING_ERROR = 2  # the drive cannot follow its target


class Status(IntEnum):
    OK = 0
    NO_FEEDBACK = 1  # no valid feedback matched this cycle's SYNC before the deadline
    INACTIVE = 2  # a command was refused because the hardware is not active
    BUS_ERROR = 3  # the bus refused a frame


@dataclass(slots=True)
class Measurement:
    """Filled in place by `read` each cycle (no allocation per cycle)."""

    position: float = 0.0  # rad at the load, unwrapped
    counts: int = 0  # the same, in encoder counts (what estimators difference or track)
    velocity: float = 0.0  # rad/s at the load, as the drive reports it
    # Seconds between this sample and the previous valid one, on the drive's clock when both
    # carried its SampleTime, else between their SYNCs on the controller's; 0 for the first.
    sample_interval_s: float = 0.0
    drive_state: DriveState = DriveState.DISABLED
    fault_code: int = 0  # the drive's own code for its fault (protocol-specific data)
    warnings: DriveWarning = DriveWarning.NONE
    sync_to_feedback_s: float = 0.0  # on the monotonic clock, SYNC sent to feedback matched
    heartbeat_t: float = 0.0  # loop time of the servo's last valid heartbeat
    servo_protocol: int = -1  # the protocol version its heartbeat announces; -1: none heard


@dataclass(slots=True)
class LinkCounters:
    syncs: int = 0
    feedback: int = 0
    stale_frames: int = 0  # a counter from an earlier cycle
    duplicate_frames: int = 0  # the counter of feedback already taken
    malformed_frames: int = 0  # wrong length or checksum
    unknown_frames: int = 0
    error_frames: int = 0
    commands: int = 0
    refused_commands: int = 0
    held_until_enabled: int = 0  # non-zero commands sent as zero: amplifier not seen enabled
    send_errors: int = 0
    heartbeats: int = 0


@dataclass(frozen=True)
class BringUpStep:
    """One line of a drive's bring-up as `rtctl check` shows it: the check it belongs to
    (`line`), passed or not, what was found or went wrong, and on failure what to look at."""

    line: str
    ok: bool
    text: str
    hint: str = ""


@dataclass(frozen=True)
class Supervision:
    """What a drive does on its own that `rtctl check` compares against: its heartbeat period
    and where that comes from, and its watchdog on the controller (what stopping trips it, the
    time it was set to, None where the drive's own firmware sets it, and where that is set)."""

    heartbeat_s: float
    heartbeat_from: str  # e.g. "the DBC says"
    heartbeat_setting: str  # where a wrong period is put right
    watchdog_trigger: str  # e.g. "commands stopped"
    watchdog_s: float | None
    watchdog_setting: str


class ServoHardware(Protocol):
    measurement: Measurement
    counters: LinkCounters
    # The bring-up's lines, as far as it got (empty for a protocol with none to report).
    bringup_steps: list[BringUpStep]

    @property
    def active(self) -> bool: ...

    def configure(self) -> None: ...

    def activate(self) -> None: ...

    def read(self) -> Status: ...

    def write(self, command: float) -> Status: ...

    def deactivate(self) -> None: ...

    def shutdown(self) -> None: ...

    def request_fault_reset(self) -> None:
        """Ask the amplifier, with the next command, to clear its fault."""

    def quick_stop(self) -> None:
        """A safe stop: the drive brings the motor to rest its own way."""

    @property
    def command_resolution(self) -> float: ...

    def describe_fault(self, code: int) -> str:
        """The drive's fault code in words, as its protocol names it."""

    def is_watchdog_fault(self, code: int) -> bool:
        """The fault is the drive's own watchdog on the controller (commands or heartbeat
        stopped): what `rtctl check` provokes on purpose."""

    @property
    def supervision(self) -> Supervision | None:
        """What the drive watches and sends on its own; None before configure."""

    @property
    def state_name(self) -> str:
        """The drive's state as its protocol names it (CiA 402's six, the testbed's three)."""


# Compiled (tools/build_native.py), a backend written in plain Python (a user's, a test's)
# may still derive from it.
@mypyc_attr(allow_interpreted_subclasses=True)
class HardwareBase:
    """The lifecycle every backend shares, so each one implements only its protocol's steps
    (`_configure`, `_activate`, `_read`, `_write`, `_deactivate`, `_shutdown`):

    - configure before activate; a configured backend configured again does nothing;
    - read before configure, and write while inactive, are refused with Status.INACTIVE
      (a refused command is counted), never raised: the loop's hot path does not unwind;
    - deactivate is safe at any time; shutdown deactivates first, runs once, and any later
      call does nothing; nothing is configured after it;
    - `with backend:` shuts it down however the block ends.
    """

    def __init__(self) -> None:
        self.measurement = Measurement()
        self.counters = LinkCounters()
        self.bringup_steps: list[BringUpStep] = []
        self._configured = False
        self._active = False
        self._closed = False

    @property
    def active(self) -> bool:
        return self._active

    def configure(self) -> None:
        if self._closed:
            raise HardwareError("the hardware was shut down")
        if not self._configured:
            self._configure()
            self._configured = True

    def activate(self) -> None:
        if not self._configured:
            raise HardwareError("activate before configure")
        self._activate()
        self._active = True

    def read(self) -> Status:
        if not self._configured:
            return Status.INACTIVE
        return self._read()

    def write(self, command: float) -> Status:
        if not self._active:
            self.counters.refused_commands += 1
            return Status.INACTIVE
        return self._write(command)

    def deactivate(self) -> None:
        if self._configured and not self._closed:
            self._deactivate()
        self._active = False

    def shutdown(self) -> None:
        if self._closed:
            return
        try:
            self.deactivate()
            if self._configured:
                self._shutdown()
        finally:
            self._closed = True
            self._configured = False

    def __enter__(self) -> HardwareBase:
        return self

    def __exit__(self, *exc: object) -> None:
        self.shutdown()

    # -- each backend's own steps --------------------------------------------------------------
    def _configure(self) -> None:
        """Build frames and buffers, bring the drive up to where it can be enabled."""

    def _activate(self) -> None:
        """Anything beyond what `write` does on its first commands (the enable handshake)."""

    def _read(self) -> Status:
        raise NotImplementedError

    def _write(self, command: float) -> Status:
        raise NotImplementedError

    def _deactivate(self) -> None:
        """Take the drive's output off (a zero command, the enable withdrawn)."""

    def _shutdown(self) -> None:
        """Leave the bus: the last frames (a stopped heartbeat), nothing after."""

    def request_fault_reset(self) -> None:
        """Ask the amplifier, with the next command, to clear its fault."""

    def quick_stop(self) -> None:
        """A safe stop: the drive brings the motor to rest its own way (CiA 402's quick stop).
        A drive with none (the testbed amplifier) is disabled when the run closes."""

    @property
    def command_resolution(self) -> float:
        """The smallest step of the command the drive takes, in command units (0: finer than
        anything that matters here)."""
        return 0.0

    def describe_fault(self, code: int) -> str:
        return f"code {code}"

    def is_watchdog_fault(self, code: int) -> bool:
        del code
        return False

    @property
    def supervision(self) -> Supervision | None:
        return None

    @property
    def state_name(self) -> str:
        return self.measurement.drive_state.name.lower()


class FrameSink(Protocol):
    """Where the driver reports each frame: t, id, dlc, direction (1 received, 0 sent), data."""

    def push(self, *values: Any) -> object: ...


class RowSink(Protocol):
    def push(self, *values: Any) -> object: ...


@dataclass
class Backend:
    """What a backend factory returns: the hardware and what else it started (sim device)."""

    hardware: ServoHardware
    close: Callable[[], None] = lambda: None
    extras: dict[str, object] = field(default_factory=dict)
    threads: tuple[threading.Thread, ...] = ()  # threads the backend runs (sim device)
    # The plant's true velocity now, where the backend simulates one; None on a rig.
    true_velocity: Callable[[], float] | None = None


# (t, level, kind, message): something worth a line in the run's /events (a bring-up step).
EventSink = Callable[[float, str, str, str], None]


@dataclass(frozen=True)
class BackendSinks:
    """Where a backend reports what it sees; None: not recorded. `frames`: every CAN frame;
    `plant`: the simulated plant's rows (t, velocity, friction, command, position); `events`:
    what the backend did on the way (each step of a drive's bring-up)."""

    frames: FrameSink | None = None
    plant: RowSink | None = None
    events: EventSink | None = None

    def event(self, t: float, level: str, kind: str, message: str) -> None:
        if self.events is not None:
            self.events(t, level, kind, message)


S_contra = TypeVar("S_contra", contravariant=True)


class BackendFactory(Protocol[S_contra]):
    """Opens a backend from its own settings section (rtctl.config.hardware), the clock its
    frames and rows are stamped with, and the sinks: never the run's whole config."""

    def __call__(
        self, settings: S_contra, now: Callable[[], float], sinks: BackendSinks
    ) -> Backend: ...
