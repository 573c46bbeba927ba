"""The simulated rig: an amplifier and an encoder that answer on the CAN bus.

It is a device on the bus, not a fake driver: it sees only frames, speaks config/testbed.dbc
through rtctl's codec, and drives a plant. On each SYNC it advances the plant (one period in
lockstep, the elapsed monotonic time in real time) under the command it holds (zero-order
hold), then answers with encoder feedback and amplifier status carrying the SYNC's counter.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import can

from rtctl.protocol import (
    AMP_DISABLED,
    AMP_ENABLED,
    NODE_OPERATIONAL,
    TestbedProtocol,
    set_payload,
)
from sim.plant import Plant

HEARTBEAT_PERIOD_S = 0.1
_WRAP = 1 << 24
_HALF = 1 << 23


class RowSink(Protocol):
    def push(self, *values: Any) -> object: ...


@dataclass
class DeviceCounters:
    syncs: int = 0
    commands: int = 0
    bad_commands: int = 0  # wrong length or checksum
    stale_commands: int = 0  # counter did not advance
    unknown_frames: int = 0


@dataclass(frozen=True)
class DeviceSettings:
    period_s: float
    substeps: int
    amplifier_limit: float
    counts_per_rev: int
    velocity_mode: str  # "ideal" | "difference"
    lockstep: bool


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
        self.state = AMP_DISABLED
        self.command = 0.0  # as received
        self.applied = 0.0  # after enable and saturation
        self.saturated = False
        self._last_command_counter = -1
        self._last_sync_time: float | None = None
        self._last_counts = 0
        self._next_heartbeat = 0.0
        self._heartbeat_counter = 0
        self._counts_per_rad = settings.counts_per_rev / (2.0 * math.pi)
        p = protocol
        self._feedback = can.Message(
            arbitration_id=p.feedback.frame_id,
            is_extended_id=False,
            data=bytearray(p.feedback.length),
        )
        self._status = can.Message(
            arbitration_id=p.status.frame_id, is_extended_id=False, data=bytearray(p.status.length)
        )
        self._heartbeat = can.Message(
            arbitration_id=p.servo_heartbeat.frame_id,
            is_extended_id=False,
            data=bytearray(p.servo_heartbeat.length),
        )
        self._sync_id = p.sync.frame_id
        self._command_id = p.command.frame_id
        self._controller_heartbeat_id = p.controller_heartbeat.frame_id

    # -- bus service -------------------------------------------------------------------------
    def service(self) -> None:
        """Handle every frame already waiting (lockstep: called by the driver's pump)."""
        recv = self.bus.recv
        msg = recv(0.0)
        while msg is not None:
            self.handle(msg)
            msg = recv(0.0)

    def serve_forever(self, stop: threading.Event, poll_s: float = 0.05) -> None:
        """Real time: block on the bus and answer frames until `stop` is set."""
        while not stop.is_set():
            msg = self.bus.recv(poll_s)
            if msg is not None:
                self.handle(msg)

    def handle(self, msg: can.Message) -> None:
        fid = msg.arbitration_id
        if fid == self._sync_id:
            values = self.protocol.sync.unpack(msg.data)
            if values is not None:
                self._on_sync(values[0])
        elif fid == self._command_id:
            self._on_command(msg.data)
        elif fid != self._controller_heartbeat_id:
            self.counters.unknown_frames += 1

    # -- behaviour ---------------------------------------------------------------------------
    def _on_command(self, data: bytearray) -> None:
        values = self.protocol.command.unpack(data)
        if values is None:
            self.counters.bad_commands += 1
            return
        counter, enable, _fault_reset, command = values
        if counter == self._last_command_counter:
            self.counters.stale_commands += 1
            return
        self._last_command_counter = counter
        self.counters.commands += 1
        self.state = AMP_ENABLED if enable else AMP_DISABLED
        self.command = command
        limit = self.settings.amplifier_limit
        if self.state != AMP_ENABLED:
            self.applied, self.saturated = 0.0, False
        elif abs(command) > limit:
            self.applied, self.saturated = math.copysign(limit, command), True
        else:
            self.applied, self.saturated = command, False

    def _on_sync(self, counter: int) -> None:
        s = self.settings
        self.counters.syncs += 1
        t = self.now()
        if self._last_sync_time is None:
            dt = 0.0
        elif s.lockstep:
            dt = s.period_s
        else:
            dt = t - self._last_sync_time
        self._last_sync_time = t
        plant = self.plant
        if dt > 0.0:
            # In real time a late SYNC means a longer step; keep each sub-step near nominal.
            n = s.substeps if s.lockstep else max(1, round(s.substeps * dt / s.period_s))
            plant.advance(self.applied, dt, n)
        counts = round(plant.position * self._counts_per_rad)
        if s.velocity_mode == "ideal" or dt <= 0.0:
            velocity = plant.velocity
        else:
            velocity = (counts - self._last_counts) / self._counts_per_rad / dt
        self._last_counts = counts
        wrapped = (counts + _HALF) % _WRAP - _HALF
        p = self.protocol
        set_payload(self._feedback, p.feedback.pack(counter, wrapped, velocity))
        self.bus.send(self._feedback)
        set_payload(
            self._status, p.status.pack(counter, self.state, 0, self.applied, self.saturated, False)
        )
        self.bus.send(self._status)
        if self.plant_sink is not None:
            self.plant_sink.push(
                t, plant.velocity, plant.friction_force, self.applied, plant.position
            )
        if t >= self._next_heartbeat:
            self._next_heartbeat = t + HEARTBEAT_PERIOD_S
            self._heartbeat_counter = (self._heartbeat_counter + 1) & 0xFF
            set_payload(
                self._heartbeat, p.servo_heartbeat.pack(NODE_OPERATIONAL, self._heartbeat_counter)
            )
            self.bus.send(self._heartbeat)
