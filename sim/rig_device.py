"""The simulated rig: an amplifier and an encoder that answer on the CAN bus.

It is a device on the bus, not a fake driver: it sees only frames, speaks config/testbed.dbc
through rtctl's codec, and drives a plant. On each SYNC it advances the plant (one period in
lockstep, the elapsed monotonic time in real time) under the command it holds (zero-order
hold), then answers with encoder feedback and amplifier status carrying the SYNC's counter.

The amplifier behaves as the protocol says a real one must: disabled until a valid command
asks for Enable; a fault (its own command watchdog, or an injected overcurrent) holds the
output at zero until a command asks for FaultReset with Enable cleared. Commands whose checksum,
length or rolling counter is wrong are rejected and counted. A non-zero command that arrives
while the amplifier is not enabled is counted as unsafe: the controller must never send one.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from dataclasses import dataclass, field

import can

from rtctl.config import FaultsConfig
from rtctl.core.hal import RowSink
from rtctl.core.plant import Plant
from rtctl.protocol.codec import (
    AMP_DISABLED,
    AMP_ENABLED,
    AMP_FAULT,
    FAULT_COMMAND_TIMEOUT,
    FAULT_NONE,
    FAULT_OVERCURRENT,
    NODE_OPERATIONAL,
    TestbedProtocol,
    payload,
    set_payload,
)
from sim.faults import FaultInjector
from sim.sensing import SimEncoder


@dataclass
class DeviceCounters:
    syncs: int = 0
    commands: int = 0
    bad_commands: int = 0  # wrong length or checksum
    stale_commands: int = 0  # counter repeated or older than the last accepted one
    unknown_frames: int = 0
    unsafe_commands: int = 0  # non-zero command while not enabled
    watchdog_trips: int = 0
    fault_resets: int = 0
    bus_errors: int = 0  # the interface could not deliver a frame (real time only)


@dataclass(frozen=True)
class DeviceSettings:
    period_s: float
    substeps: int
    amplifier_limit: float
    command_timeout_s: float
    counts_per_rev: int
    velocity_mode: str  # "ideal" | "difference" | "tracking"
    lockstep: bool
    faults: FaultsConfig = field(default_factory=FaultsConfig)
    tracking_bandwidth_hz: float = 50.0
    latency_s: float = 0.0
    encoder_sign: int = 1  # the wiring (sim.wiring): -1 is wired the wrong way round
    motor_sign: int = 1
    command_step: float = 0.0  # the amplifier's command resolution (0: the DBC's)
    apply_at_sync: bool = False  # a command acts from the next SYNC, not on arrival


class SimRigDevice:
    def __init__(
        self,
        bus: can.BusABC,
        protocol: TestbedProtocol,
        plant: Plant,
        settings: DeviceSettings,
        now: Callable[[], float],
        plant_sink: RowSink | None = None,
    ) -> None:
        self.bus = bus
        self.protocol = protocol
        self.plant = plant
        self.settings = settings
        self.now = now
        self.plant_sink = plant_sink
        self.counters = DeviceCounters()
        self.faults = FaultInjector(settings.faults)
        self.state = AMP_DISABLED
        self.fault_code = FAULT_NONE
        self.applied = 0.0  # after enable and saturation
        self.saturated = False
        # apply_at_sync: the command received since the last SYNC, applied at the next
        self._pending = 0.0
        self._pending_saturated = False
        self._last_command_counter: int | None = None
        self._last_command_time = 0.0
        self._last_sync_time: float | None = None
        self._sample_stamp = 0
        self._next_heartbeat = 0.0
        self._heartbeat_counter = 0
        self._held: list[can.Message] = []  # delayed feedback, sent at the next SYNC
        self.encoder = SimEncoder(
            settings.counts_per_rev,
            settings.velocity_mode,
            settings.tracking_bandwidth_hz,
            settings.latency_s,
            settings.period_s,
            settings.encoder_sign,
        )
        announced = settings.faults.protocol_version
        self._version = protocol.version if announced is None else announced
        self._heartbeats = not settings.faults.no_heartbeat
        self._watchdog = not settings.faults.watchdog_never_trips
        p = protocol

        def frame(layout_id: int, length: int) -> can.Message:
            return can.Message(
                arbitration_id=layout_id, is_extended_id=False, data=bytearray(length)
            )

        self._feedback = frame(p.feedback.frame_id, p.feedback.length)
        self._status = frame(p.status.frame_id, p.status.length)
        self._heartbeat = frame(p.servo_heartbeat.frame_id, p.servo_heartbeat.length)
        self._error = can.Message(is_error_frame=True)
        self._sync_id = p.sync.frame_id
        self._command_id = p.command.frame_id
        self._controller_heartbeat_id = p.controller_heartbeat.frame_id

    # -- bus service -------------------------------------------------------------------------
    def service(self) -> None:
        """Handle every frame already waiting (lockstep: called by the driver's pump)."""
        recv = self.bus.recv
        handle = self.handle
        msg = recv(0.0)
        while msg is not None:
            handle(msg)
            msg = recv(0.0)

    def serve_forever(self, stop: threading.Event, poll_s: float = 0.05) -> None:
        """Real time: block on the bus and answer frames until `stop` is set."""
        while not stop.is_set():
            try:
                msg = self.bus.recv(poll_s)
            except can.CanError:  # a frame the interface could not unpack: not ours to die of
                self.counters.bus_errors += 1
                continue
            if msg is not None:
                self.handle(msg)

    def handle(self, msg: can.Message) -> None:
        fid = msg.arbitration_id
        if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id:
            self.counters.unknown_frames += 1
        elif fid == self._sync_id:
            values = self.protocol.sync.unpack(payload(msg))
            if values is not None:
                self._on_sync(values[0])
        elif fid == self._command_id:
            self._on_command(payload(msg))
        elif fid != self._controller_heartbeat_id:
            self.counters.unknown_frames += 1

    # -- the amplifier -----------------------------------------------------------------------
    def _fault(self, code: int) -> None:
        self.state = AMP_FAULT
        self.fault_code = code
        self.applied, self.saturated = 0.0, False
        self._pending, self._pending_saturated = 0.0, False

    def _on_command(self, data: bytearray | bytes) -> None:
        values = self.protocol.command.unpack(data)
        if values is None:
            self.counters.bad_commands += 1
            return
        counter, enable, fault_reset, command = values
        last = self._last_command_counter
        # Accept a counter 1..127 ahead (frames may have been lost); reject repeats and
        # anything older.
        if last is not None and not 0 < (counter - last) % 256 < 128:
            self.counters.stale_commands += 1
            return
        self._last_command_counter = counter
        self._last_command_time = self.now()
        self.counters.commands += 1
        if self.state != AMP_ENABLED and command != 0.0:
            self.counters.unsafe_commands += 1
        if self.state == AMP_FAULT:
            if fault_reset and not enable:
                self.state, self.fault_code = AMP_DISABLED, FAULT_NONE
                self.counters.fault_resets += 1
            return  # a faulted amplifier drives nothing
        if not enable:
            self.state = AMP_DISABLED
            self.applied, self.saturated = 0.0, False
            self._pending, self._pending_saturated = 0.0, False
            return
        was_enabled = self.state == AMP_ENABLED
        self.state = AMP_ENABLED
        if not was_enabled:
            return  # the frame that enables applies nothing: enabled is seen first
        s = self.settings
        if s.command_step > 0.0:
            command = round(command / s.command_step) * s.command_step
        limit = s.amplifier_limit
        if abs(command) > limit:
            command, saturated = math.copysign(limit, command), True
        else:
            saturated = False
        if s.apply_at_sync:
            self._pending, self._pending_saturated = command, saturated
        else:
            self.applied, self.saturated = command, saturated

    def _on_sync(self, counter: int) -> None:
        s = self.settings
        faults = self.faults
        lockstep = s.lockstep
        self.counters.syncs += 1
        t = self.now()
        if self._last_sync_time is None:
            dt = 0.0
        elif lockstep:
            dt = s.period_s
        else:
            dt = t - self._last_sync_time
        self._last_sync_time = t
        self._sample_stamp = self.protocol.sample_stamp(t)  # when this SYNC's sample is taken
        if (
            self.state == AMP_ENABLED
            and t - self._last_command_time > s.command_timeout_s
            and self._watchdog
        ):
            self.counters.watchdog_trips += 1
            self._fault(FAULT_COMMAND_TIMEOUT)
        timed = faults.any_timed
        if timed and faults.amplifier_fault(t):
            self._fault(FAULT_OVERCURRENT)
        plant = self.plant
        if dt > 0.0:
            # In real time a late SYNC means a longer step; keep each sub-step near nominal.
            n = s.substeps if lockstep else max(1, round(s.substeps * dt / s.period_s))
            plant.advance(self.applied * s.motor_sign, dt, n)
        if s.apply_at_sync and self.state == AMP_ENABLED:
            # a synchronous drive: what arrived since the last SYNC acts from this one on
            self.applied, self.saturated = self._pending, self._pending_saturated
        if self.plant_sink is not None:
            self.plant_sink.push(
                t, plant.velocity, plant.friction_force, self.applied, plant.position
            )
        counts, velocity = self.encoder.sample(t, dt, plant.position, plant.velocity)
        if timed:
            if faults.silent(t):
                return
            counts, velocity = faults.encoder(t, counts, velocity)
        wrapped = self.protocol.wrap(counts)
        p = self.protocol
        send = self.bus.send
        if faults.any_random:
            self._answer_with_faults(counter, wrapped, velocity)
        else:
            set_payload(self._feedback, p.feedback.pack(counter, wrapped, velocity))
            send(self._feedback)
            self._send_status(counter)
        if t >= self._next_heartbeat and self._heartbeats:
            # On a fixed schedule: t + period would drift by up to a cycle per beat.
            self._next_heartbeat = max(self._next_heartbeat + self.protocol.heartbeat_period_s, t)
            self._heartbeat_counter = (self._heartbeat_counter + 1) & 0xFF
            set_payload(
                self._heartbeat,
                p.servo_heartbeat.pack(NODE_OPERATIONAL, self._heartbeat_counter, self._version),
            )
            send(self._heartbeat)

    def _send_status(self, counter: int) -> None:
        set_payload(
            self._status,
            self.protocol.status.pack(
                counter,
                self.state,
                self.fault_code,
                self.applied,
                self.saturated,
                self.fault_code == FAULT_COMMAND_TIMEOUT,
                self._sample_stamp,
            ),
        )
        self.bus.send(self._status)

    def _answer_with_faults(self, counter: int, wrapped: int, velocity: float) -> None:
        faults = self.faults
        send = self.bus.send
        for late in self._held:
            send(late)
        self._held = []
        if faults.error_frame():
            send(self._error)
        if faults.drop():
            return
        data = faults.corrupt(self.protocol.feedback.pack(counter, wrapped, velocity))
        frame = can.Message(
            arbitration_id=self._feedback.arbitration_id, data=data, is_extended_id=False
        )
        if faults.delay():
            self._held.append(frame)
        else:
            send(frame)
            if faults.duplicate():
                send(frame)
        self._send_status(counter)
