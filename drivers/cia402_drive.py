"""The CiA 402 driver: a drive over CANopen in cyclic synchronous torque, the same loop, safety
and logging as the testbed driver.

Set-up is drivers/cia402_bringup.py (the `canopen` library: SDO, NMT). The cycle keeps the
library out of the way: raw python-can frames through codecs built once from the mapping read
back from the drive, no SDO.

Each `read` sends SYNC (the loop owns the clock) and collects this SYNC's TPDOs against the
deadline: a TPDO carries no counter, so frames already waiting when SYNC goes out are stale,
and of one TPDO arriving twice in a cycle the last counts. EMCY frames are decoded into
events, and any but an error reset is a fault the loop stops on; the drive's heartbeat is
watched (a boot-up mid-run, or a state other than operational, is a fault too). Each `write`
steps the CiA 402 state machine one command toward the state wanted (the table in
rtctl/protocol/cia402.py, the simulated drive's too) and sends the RPDO: the controlword and
the target torque in per mille of the rated torque. The driver never sends a non-zero torque
to a drive it has not seen in operation enabled in this cycle's statusword.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Final

import can

from drivers.cia402_bringup import BringUp, Cia402BringUp, report
from drivers.cia402_states import (
    DRIVE_STATES,
    EMCY_FAULT,
    LEFT_OPERATIONAL,
    WATCHDOG_FAULTS,
    describe_fault,
)
from rtctl.config.hardware import DriverSettings
from rtctl.core.hal import BackendSinks, DriveState, DriveWarning, HardwareBase, Status, Supervision
from rtctl.errors import HardwareError
from rtctl.protocol import cia402 as co
from rtctl.protocol.codec import payload, set_payload

_OK: Final = Status.OK
_NO_FEEDBACK: Final = Status.NO_FEEDBACK
_BUS_ERROR: Final = Status.BUS_ERROR


class Cia402Driver(HardwareBase):
    def __init__(
        self,
        bus: can.BusABC,
        settings: DriverSettings,
        now: Callable[[], float],
        sinks: BackendSinks,
        pump: Callable[[], None] | None = None,
    ) -> None:
        super().__init__()
        self.bus = bus
        self.settings = settings
        self.cfg = settings.cia402
        self.now = now
        self.sinks = sinks
        self.frame_sink = sinks.frames
        self.pump = pump
        self.feedback_timeout_s = settings.can.feedback_timeout_s
        self.rad_per_count = 2.0 * math.pi / settings.counts_per_rev
        self.bringup: BringUp | None = None
        self.state = co.State.NOT_READY_TO_SWITCH_ON
        self._statusword = 0
        self._status_fresh = False
        self._raw_position: int | None = None
        self._counts = 0
        self._fault_reset_requested = False
        self._reset_edge_sent = False
        self._fault_override = 0  # an EMCY or NMT fault the drive's statusword may not show
        self._warnings = 0
        self._last_sync_t: float | None = None
        self._next_heartbeat = 0.0
        self._quick_stop = False

    # -- lifecycle -------------------------------------------------------------------------------
    def _configure(self) -> None:
        cfg = self.cfg
        bringup = Cia402BringUp(self.bus, self.settings, self.now, self.sinks, self.pump, self._log)
        try:
            up = self.bringup = bringup.run()
        except HardwareError as exc:
            self.bringup_steps = report(bringup.result, str(exc))
            raise
        self.bringup_steps = report(up, None)
        assert up.rpdo is not None
        self.node_id = up.node_id
        self._rpdo = up.rpdo
        self._rpdo_frame = can.Message(
            arbitration_id=up.rpdo.cob_id, data=bytearray(up.rpdo.length), is_extended_id=False
        )
        self._i_cw = up.rpdo.index("controlword")
        self._sync = can.Message(arbitration_id=co.SYNC_ID, data=bytearray(), is_extended_id=False)
        self._beat = can.Message(
            arbitration_id=co.HEARTBEAT_BASE + cfg.controller_node_id,
            data=bytearray((co.OPERATIONAL,)),
            is_extended_id=False,
        )
        self._heartbeat_period = cfg.controller_heartbeat_ms / 1000.0
        self._tpdos = {codec.cob_id: k for k, codec in enumerate(up.tpdos)}
        self._codecs = up.tpdos
        # Each TPDO's values as last received, and whether this SYNC brought them: a TPDO lost
        # this cycle leaves its objects at their last values (a velocity does not read zero
        # because its frame was late); only the statusword's must be fresh.
        self._latest: list[tuple[int, ...] | None] = [None] * len(up.tpdos)
        self._fresh = [False] * len(up.tpdos)
        self._emcy_id = co.EMCY_BASE + up.node_id
        self._beat_id = co.HEARTBEAT_BASE + up.node_id
        self._sdo_id = co.SDO_TX_BASE + up.node_id
        self._where = {name: up.locate(name) for name in co.OBJECTS}
        # N·m at the load per per mille: rated torque (mN·m, motor) through the gear
        self._nm_per_permille = up.rated_torque_mnm / 1e6 * cfg.gear_ratio
        self._most = min(up.max_torque_permille, 32767)
        if cfg.velocity_unit == "rpm":
            self._rad_s_per_unit = 2.0 * math.pi / 60.0 / cfg.gear_ratio
        else:
            self._rad_s_per_unit = self.rad_per_count

    def _deactivate(self) -> None:
        self._send_rpdo(co.Command.DISABLE_VOLTAGE, 0)

    def quick_stop(self) -> None:
        if self.configured_and_open():
            self._quick_stop = True
            self._send_rpdo(co.Command.QUICK_STOP, 0)

    def configured_and_open(self) -> bool:
        return self._configured and not self._closed

    def _shutdown(self) -> None:
        """Leave the drive disabled and pre-operational, its watch on the controller off (the
        controller's heartbeat stops now): a clean end is no fault."""
        nid = self.node_id
        if self.bringup is not None and self.bringup.heartbeat_consumer:
            # An expedited SDO download of 0x1016:1 = 0, not waited for: the cycle's bus.
            request = bytes((0x23, 0x16, 0x10, 0x01, 0, 0, 0, 0))
            self._send(can.Message(arbitration_id=co.SDO_RX_BASE + nid, data=request))
        self._send(can.Message(arbitration_id=co.NMT_ID, data=bytes((co.NMT_PRE_OPERATIONAL, nid))))

    @property
    def command_resolution(self) -> float:
        return getattr(self, "_nm_per_permille", 0.0)

    # -- the cycle ---------------------------------------------------------------------------------
    def _read(self) -> Status:
        bus_recv = self.bus.recv
        self._drain(stale=True)  # waiting before SYNC: an earlier cycle's, or not ours
        if not self._send(self._sync):
            return _BUS_ERROR
        self.counters.syncs += 1
        sync_t = self.now()
        t_sync = time.monotonic()
        fresh = self._fresh
        for k in range(len(fresh)):
            fresh[k] = False
        if self.pump is not None:
            self.pump()
        deadline = t_sync + self.feedback_timeout_s
        polled = self.pump is not None
        waiting = len(fresh)
        while waiting:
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
            if self._accept(msg, stale=False) and not polled:
                waiting = fresh.count(False)
                if not waiting:
                    self.measurement.sync_to_feedback_s = time.monotonic() - t_sync
        if polled:
            self._drain(stale=False)
            self.measurement.sync_to_feedback_s = time.monotonic() - t_sync
        return self._take(sync_t)

    def _drain(self, stale: bool) -> None:
        """Sort every frame already waiting; an interface's error on one (a frame it could
        not unpack) is counted, and the next is read."""
        bus_recv = self.bus.recv
        while True:
            try:
                msg = bus_recv(0.0)
            except can.CanError:
                self.counters.error_frames += 1
                continue
            if msg is None:
                return
            self._accept(msg, stale=stale)

    def _take(self, sync_t: float) -> Status:
        status_at = self._where["statusword"]
        first = self._latest[status_at[0]] if self._fresh[status_at[0]] else None
        self._status_fresh = first is not None
        m = self.measurement
        if first is None:
            if not self._fault_override:
                return _NO_FEEDBACK
            # The drive said it faulted or reset (EMCY, boot-up) and sends no statusword: that
            # is this cycle's news, not a lost frame.
            m.drive_state, m.fault_code = DriveState.FAULT, self._fault_override
            m.sample_interval_s = (
                sync_t - self._last_sync_t if self._last_sync_t is not None else 0.0
            )
            self._last_sync_t = sync_t
            return _OK
        self.counters.feedback += 1
        self._statusword = statusword = first[status_at[1]]
        self.state = co.state_of(statusword)
        m.drive_state = DRIVE_STATES[self.state]
        code = self._value("error_code")
        m.fault_code = code if code is not None else 0
        if self._fault_override:
            m.drive_state, m.fault_code = DriveState.FAULT, self._fault_override
        self._read_warnings(statusword, sync_t)
        position = self._value("position")
        if position is not None:
            if self._raw_position is None:
                self._counts = position
            else:
                self._counts += (position - self._raw_position + (1 << 31)) % (1 << 32) - (1 << 31)
            self._raw_position = position
            m.counts = self._counts
            m.position = self._counts * self.rad_per_count
        velocity = self._value("velocity")
        last = self._last_sync_t
        interval = sync_t - last if last is not None else 0.0
        m.sample_interval_s = interval
        self._last_sync_t = sync_t
        m.velocity = velocity * self._rad_s_per_unit if velocity is not None else 0.0
        return _OK

    def _value(self, name: str) -> int | None:
        k, at = self._where[name]
        if k < 0:
            return None
        values = self._latest[k]
        return values[at] if values is not None else None

    def _read_warnings(self, statusword: int, t: float) -> None:
        if not statusword & (co.SW_INTERNAL_LIMIT | co.SW_FOLLOWING_ERROR) and not self._warnings:
            return  # nothing reported, nothing was
        warnings = 0
        if statusword & co.SW_INTERNAL_LIMIT:
            warnings |= DriveWarning.INTERNAL_LIMIT
        if statusword & co.SW_FOLLOWING_ERROR:
            warnings |= DriveWarning.FOLLOWING_ERROR
        new = warnings & ~self._warnings
        self._warnings = warnings
        self.measurement.warnings = DriveWarning(warnings)
        if new & DriveWarning.INTERNAL_LIMIT:
            self.sinks.event(t, "warning", "drive", "the drive reports its internal limit active")
        if new & DriveWarning.FOLLOWING_ERROR:
            self.sinks.event(t, "error", "drive", "the drive reports a following error")

    def _accept(self, msg: can.Message, stale: bool) -> bool:
        """Sort one frame; True for a TPDO of this SYNC."""
        if self.frame_sink is not None:
            self._log(msg, 1)
        if msg.is_error_frame:
            self.counters.error_frames += 1
            return False
        if msg.is_remote_frame or msg.is_extended_id:
            self.counters.unknown_frames += 1
            return False
        fid = msg.arbitration_id
        k = self._tpdos.get(fid, -1)
        if k >= 0:
            values = self._codecs[k].unpack(payload(msg))
            if values is None:
                self.counters.malformed_frames += 1
                return False
            if stale:
                self.counters.stale_frames += 1
                return False
            if self._fresh[k]:
                self.counters.duplicate_frames += 1
            self._latest[k] = values
            self._fresh[k] = True
            return True
        if fid == self._emcy_id:
            self._on_emcy(payload(msg))
        elif fid == self._beat_id:
            self._on_heartbeat(payload(msg))
        else:
            self.counters.unknown_frames += 1  # an SDO answer nobody asked for, another node's
        return False

    def _on_emcy(self, data: bytes | bytearray) -> None:
        emcy = co.emergency(data)
        t = self.now()
        if emcy is None:
            self.counters.malformed_frames += 1
            return
        if emcy.code == 0:
            self.sinks.event(t, "info", "emcy", emcy.text())
            return
        self.sinks.event(t, "error", "emcy", emcy.text())
        if not self._fault_override:
            self._fault_override = EMCY_FAULT + emcy.code

    def _on_heartbeat(self, data: bytes | bytearray) -> None:
        if len(data) != 1:
            self.counters.malformed_frames += 1
            return
        self.counters.heartbeats += 1
        state = data[0]
        self.measurement.heartbeat_t = self.now()
        if state != co.OPERATIONAL and not self._fault_override:
            self._fault_override = LEFT_OPERATIONAL + state
            what = "reset itself (boot-up)" if state == co.BOOTUP else "left operational"
            self.sinks.event(
                self.now(), "error", "drive", f"the drive {what}: NMT state 0x{state:02X}"
            )

    def request_fault_reset(self) -> None:
        self._fault_reset_requested = True

    def _write(self, command: float) -> Status:
        if not math.isfinite(command):
            command = 0.0
        state = self.state
        if self._quick_stop:
            word = co.Command.QUICK_STOP
        elif state in (co.State.FAULT, co.State.FAULT_REACTION_ACTIVE) or self._fault_override:
            word = co.Command.DISABLE_VOLTAGE
            if self._fault_reset_requested and self._reset_edge_sent:
                word = co.Command.FAULT_RESET  # bit 7 low last cycle: this is the edge
                self._fault_reset_requested = False
                self._fault_override = 0
            self._reset_edge_sent = self._fault_reset_requested
        else:
            word = co.TOWARD_ENABLED[state]
        torque = 0
        if state == co.State.OPERATION_ENABLED and self._status_fresh and not self._fault_override:
            torque = round(command / self._nm_per_permille)
            most = self._most
            torque = most if torque > most else (-most if torque < -most else torque)
        elif command != 0.0:
            self.counters.held_until_enabled += 1
        ok = self._send_rpdo(word, torque)
        t = self.now()
        if t >= self._next_heartbeat:
            self._next_heartbeat = max(self._next_heartbeat + self._heartbeat_period, t)
            self._send(self._beat)
        return _OK if ok else _BUS_ERROR

    # -- frames ------------------------------------------------------------------------------------
    def _send_rpdo(self, controlword: int, torque: int) -> bool:
        if self._i_cw == 0:
            data = self._rpdo.pack(int(controlword), torque)
        else:
            data = self._rpdo.pack(torque, int(controlword))
        set_payload(self._rpdo_frame, data)
        ok = self._send(self._rpdo_frame)
        if ok:
            self.counters.commands += 1
        return ok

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
        if self.frame_sink is not None:
            self.frame_sink.push(
                self.now(), msg.arbitration_id, msg.dlc, direction, bytes(payload(msg))
            )

    # -- faults in words -------------------------------------------------------------------------
    def describe_fault(self, code: int) -> str:
        return describe_fault(code)

    @property
    def supervision(self) -> Supervision | None:
        up = getattr(self, "bringup", None)
        return up.supervision(self.cfg) if up is not None and up.rpdo is not None else None

    @property
    def state_name(self) -> str:
        return self.state.name.lower().replace("_", " ")

    def is_watchdog_fault(self, code: int) -> bool:
        return code in WATCHDOG_FAULTS
