"""The servo driver on CAN: the same lines run against the rig (socketcan) and the simulated
rig device (the lockstep wire or python-can's virtual bus).

Each `read` sends SYNC and waits, against a deadline, for the encoder feedback and amplifier
status whose counter matches it. Anything else that arrives is sorted and counted: stale
counters, wrong lengths and bad checksums, unknown ids, error frames. Nothing that arrives can
raise out of the driver. Frames are built once and reused. Payloads are immutable bytes
(see `rtctl.protocol.codec.set_payload`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Final

import can

from rtctl.core.hal import DriveState, FrameSink, HardwareBase, Status, Supervision
from rtctl.protocol.codec import (
    AMP_DISABLED,
    AMP_ENABLED,
    AMP_FAULT,
    FAULT_COMMAND_TIMEOUT,
    FAULT_NAMES,
    NODE_OPERATIONAL,
    NODE_STOPPED,
    TestbedProtocol,
    payload,
    set_payload,
)

# Module constants: an enum member is an attribute lookup on its class at each return, and
# Final makes a constant a C static once compiled (tools/build_native.py).
_OK: Final = Status.OK
_NO_FEEDBACK: Final = Status.NO_FEEDBACK
_BUS_ERROR: Final = Status.BUS_ERROR
_ENABLED: Final = DriveState.ENABLED
_FAULT: Final = DriveState.FAULT
# The DBC's amplifier states (AmplifierStatus.State) as the HAL's; a value the DBC does not
# define is a drive in a state nobody knows, so it counts as a fault.
# What `_accept` found a frame to be.
_OTHER: Final = 0  # anything but this cycle's answer (counted where it belongs)
_FEEDBACK: Final = 1  # the encoder feedback matching this cycle's SYNC
_STATUS: Final = 2  # the amplifier status matching it
_DRIVE_STATES: Final = {
    AMP_DISABLED: DriveState.DISABLED,
    AMP_ENABLED: DriveState.ENABLED,
    AMP_FAULT: DriveState.FAULT,
}


class CanServoDriver(HardwareBase):
    def __init__(
        self,
        bus: can.BusABC,
        protocol: TestbedProtocol,
        *,
        counts_per_rev: int,
        feedback_timeout_s: float,
        now: Callable[[], float],
        frame_sink: FrameSink | None = None,
        pump: Callable[[], None] | None = None,
    ) -> None:
        """`pump`, if given, is called after SYNC is sent and before the driver listens: an
        in-process device answers synchronously there (lockstep), so the driver then only polls
        what is already queued instead of waiting out a wall-clock deadline."""
        super().__init__()
        self.bus = bus
        self.protocol = protocol
        self.rad_per_count = 2.0 * math.pi / counts_per_rev
        self.feedback_timeout_s = feedback_timeout_s
        self.now = now
        self.frame_sink = frame_sink
        self.pump = pump
        self._sync_counter = 0
        self._command_counter = 0
        self._heartbeat_counter = 0
        self._next_heartbeat = 0.0
        self._raw_counts: int | None = None
        self._counts = 0
        self._sync_t = 0.0  # controller time of this cycle's SYNC
        self._sample_stamp = 0  # the drive's SampleTime in this cycle's status
        self._last_sample_sync_t: float | None = None  # the last valid sample's SYNC time
        self._last_sample_stamp: int | None = None  # ... and its SampleTime, if it had one
        self._last_feedback_counter = -1
        self._fault_reset_requested = False
        self._status_fresh = False  # this cycle's amplifier status (matching counter) arrived

    # -- lifecycle (the guards are HardwareBase's) ---------------------------------------------
    def _configure(self) -> None:
        p = self.protocol

        def frame(layout_id: int, length: int) -> can.Message:
            return can.Message(
                arbitration_id=layout_id, is_extended_id=False, data=bytearray(length)
            )

        self._sync = frame(p.sync.frame_id, p.sync.length)
        self._sync_payloads = [p.sync.pack(c) for c in range(256)]
        self._command = frame(p.command.frame_id, p.command.length)
        self._heartbeat = frame(p.controller_heartbeat.frame_id, p.controller_heartbeat.length)
        self._feedback_id = p.feedback.frame_id
        self._status_id = p.status.frame_id
        self._servo_heartbeat_id = p.servo_heartbeat.frame_id
        self._heartbeat_period = p.heartbeat_period_s

    def _deactivate(self) -> None:
        """Disable the amplifier output: a zero command with Enable cleared."""
        self._send_command(0.0, enable=False)

    def _shutdown(self) -> None:
        self._send_heartbeat(NODE_STOPPED)

    # -- cycle -------------------------------------------------------------------------------
    def _read(self) -> Status:
        self._sync_counter = counter = (self._sync_counter + 1) & 0xFF
        set_payload(self._sync, self._sync_payloads[counter])
        if not self._send(self._sync):
            return _BUS_ERROR
        self.counters.syncs += 1
        self._sync_t = self.now()
        t_sync = time.monotonic()
        if self.pump is not None:
            self.pump()
        deadline = t_sync + self.feedback_timeout_s
        got_feedback = got_status = False
        self._status_fresh = False
        bus_recv = self.bus.recv
        polled = self.pump is not None
        while not (got_feedback and got_status):
            timeout = 0.0 if polled else deadline - time.monotonic()
            if timeout < 0.0:
                break
            try:
                msg = bus_recv(timeout)
            except can.CanError:
                self.counters.error_frames += 1
                continue
            if msg is None:
                break
            kind = self._accept(msg, counter)
            if kind == _FEEDBACK:
                got_feedback = True
                self.measurement.sync_to_feedback_s = time.monotonic() - t_sync
            elif kind == _STATUS:
                got_status = self._status_fresh = True
        if not got_feedback:
            return _NO_FEEDBACK  # counted once, by the loop that acts on it
        self.counters.feedback += 1
        self._time_sample(got_status)
        return _OK

    def _time_sample(self, stamped: bool) -> None:
        """The interval since the last valid sample: from the drive's stamps when both samples
        have one, else from the controller's SYNC times (a status frame was lost)."""
        stamp = self._sample_stamp if stamped else None
        last_stamp, last_t = self._last_sample_stamp, self._last_sample_sync_t
        if last_t is None:
            interval = 0.0
        elif stamp is not None and last_stamp is not None:
            interval = self.protocol.sample_interval_s(stamp, last_stamp)
        else:
            interval = self._sync_t - last_t
        self.measurement.sample_interval_s = interval
        self._last_sample_stamp, self._last_sample_sync_t = stamp, self._sync_t

    def request_fault_reset(self) -> None:
        self._fault_reset_requested = True

    @property
    def command_resolution(self) -> float:
        return self.protocol.command.signal("Command").scale

    @property
    def supervision(self) -> Supervision:
        # The servo's command watchdog is its firmware's: rtctl sets no time for it.
        return Supervision(
            self.protocol.heartbeat_period_s,
            "the DBC says",
            "the servo's heartbeat period against the DBC's GenMsgCycleTime (frame "
            f"0x{self.protocol.servo_heartbeat.frame_id:X})",
            "commands stopped",
            None,
            "the drive's command watchdog setting",
        )

    def describe_fault(self, code: int) -> str:
        return FAULT_NAMES.get(code, f"code {code}")

    def is_watchdog_fault(self, code: int) -> bool:
        return code == FAULT_COMMAND_TIMEOUT

    def _write(self, command: float) -> Status:
        """Send the command, with Enable set. Unless this cycle's amplifier status reported it
        enabled, the command sent is zero (the enable handshake, and no command on a stale
        status): the driver never sends a non-zero command to an amplifier it has not just
        seen enabled. A faulted amplifier gets Enable cleared, and FaultReset only when asked
        for."""
        if not math.isfinite(command):
            command = 0.0
        state = self.measurement.drive_state
        if (state != _ENABLED or not self._status_fresh) and command != 0.0:
            self.counters.held_until_enabled += 1
            command = 0.0
        if state == _FAULT:
            ok = self._send_command(0.0, enable=False, fault_reset=self._fault_reset_requested)
            self._fault_reset_requested = False
        else:
            ok = self._send_command(command, enable=True)
        t = self.now()
        if t >= self._next_heartbeat:
            # On a fixed schedule: t + period would drift by up to a cycle per beat.
            self._next_heartbeat = max(self._next_heartbeat + self._heartbeat_period, t)
            self._send_heartbeat(NODE_OPERATIONAL)
        return _OK if ok else _BUS_ERROR

    # -- frames ------------------------------------------------------------------------------
    def _accept(self, msg: can.Message, counter: int) -> int:
        """Sort one received frame: this cycle's feedback, its status, or anything else."""
        if self.frame_sink is not None:
            self._log(msg, 1)
        if msg.is_error_frame:
            self.counters.error_frames += 1
            return _OTHER
        fid = msg.arbitration_id
        if msg.is_remote_frame or msg.is_extended_id:
            self.counters.unknown_frames += 1
            return _OTHER
        p = self.protocol
        if fid == self._feedback_id:
            feedback = p.feedback.unpack(payload(msg))
            if feedback is None:
                self.counters.malformed_frames += 1
                return _OTHER
            answers, raw_counts, velocity = feedback
            if answers != counter:
                if answers == self._last_feedback_counter:
                    self.counters.duplicate_frames += 1
                else:
                    self.counters.stale_frames += 1
                return _OTHER
            if self._last_feedback_counter == counter:
                self.counters.duplicate_frames += 1
                return _OTHER
            self._last_feedback_counter = counter
            self._take_feedback(raw_counts, velocity)
            return _FEEDBACK
        if fid == self._status_id:
            status = p.status.unpack(payload(msg))
            if status is None:
                self.counters.malformed_frames += 1
                return _OTHER
            answers, state, fault, _applied, _saturated, _watchdog, stamp = status
            if answers != counter:
                self.counters.stale_frames += 1
                return _OTHER
            m = self.measurement
            m.drive_state = _DRIVE_STATES.get(state, _FAULT)
            m.fault_code = fault
            self._sample_stamp = stamp
            return _STATUS
        if fid == self._servo_heartbeat_id:
            beat = p.servo_heartbeat.unpack(payload(msg))
            if beat is None:
                self.counters.malformed_frames += 1
            else:
                self.counters.heartbeats += 1
                self.measurement.heartbeat_t = self.now()
                _state, _beat_counter, self.measurement.servo_protocol = beat
            return _OTHER
        self.counters.unknown_frames += 1
        return _OTHER

    def _take_feedback(self, raw_counts: int, device_velocity: float) -> None:
        m = self.measurement
        if self._raw_counts is None:
            self._counts = raw_counts
        else:
            self._counts += self.protocol.unwrap(raw_counts, self._raw_counts)
        self._raw_counts = raw_counts
        m.counts = self._counts
        m.position = self._counts * self.rad_per_count
        m.velocity = device_velocity

    def _send_command(self, command: float, enable: bool, fault_reset: bool = False) -> bool:
        self._command_counter = (self._command_counter + 1) & 0xFF
        set_payload(
            self._command,
            self.protocol.command.pack(
                self._command_counter, 1 if enable else 0, 1 if fault_reset else 0, command
            ),
        )
        ok = self._send(self._command)
        if ok:
            self.counters.commands += 1
        return ok

    def _send_heartbeat(self, state: int) -> None:
        self._heartbeat_counter = (self._heartbeat_counter + 1) & 0xFF
        set_payload(
            self._heartbeat, self.protocol.controller_heartbeat.pack(state, self._heartbeat_counter)
        )
        self._send(self._heartbeat)

    def _send(self, msg: can.Message) -> bool:
        try:
            self.bus.send(msg)
        except can.CanError:
            self.counters.send_errors += 1
            return False
        if self.frame_sink is not None:
            self._log(msg, 0)
        return True

    def _log(self, msg: can.Message, direction: int) -> None:
        assert self.frame_sink is not None
        self.frame_sink.push(
            self.now(), msg.arbitration_id, msg.dlc, direction, bytes(payload(msg))
        )
