"""A simulated CiA 402 drive on the bus: an SDO server, NMT, heartbeat and EMCY over an object
dictionary loaded from an EDS (sim/cia402_dictionary.py), stepped by SYNC.

On each SYNC, in operational, as a synchronous drive does:
1. the plant advances over the interval just ended with the torque applied (one period in
   lockstep, the elapsed monotonic time in real time);
2. the encoder is sampled and the mapped TPDOs are sent (statusword, position, torque,
   velocity, error code: whatever the master mapped);
3. the RPDO received since the last SYNC is applied: the controlword steps the CiA 402 state
   machine (rtctl/protocol/cia402.py, the table the driver uses too), and the target torque,
   in per mille of the rated torque, is what the drive applies from now on — only in
   operation enabled, in cyclic synchronous torque, up to its max torque.

A current-controlled drive: torque in, the same plant, friction, encoder and amplifier limit
as the testbed rig. Its watchdog on the controller is the heartbeat consumer (0x1016): once
the controller's heartbeat has been seen, one later than the consumer time faults the drive
(EMCY 0x8130). Faults for every check of the driver (`sim.cia402.faults`, and the bus faults
of `sim.faults` on its TPDOs).
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable

import can

from rtctl.core.hal import RowSink
from rtctl.core.plant import Plant
from rtctl.protocol import cia402 as co
from rtctl.protocol.codec import payload, set_payload
from sim.cia402_dictionary import DriveDictionary
from sim.cia402_drive_settings import DriveCounters, DriveSimSettings
from sim.cia402_pdos import LIVE, Rpdo, Tpdo
from sim.faults import FaultInjector

State = co.State


class SimCia402Drive:
    def __init__(
        self,
        bus: can.BusABC,
        plant: Plant,
        settings: DriveSimSettings,
        now: Callable[[], float],
        plant_sink: RowSink | None = None,
    ) -> None:
        self.bus = bus
        self.plant = plant
        self.settings = settings
        self.now = now
        self.plant_sink = plant_sink
        self.node_id = settings.node_id
        self.counters = DriveCounters()
        self.bus_faults = FaultInjector(settings.faults)
        self.faults = settings.cia402_faults
        self.dictionary = DriveDictionary(
            settings.eds, settings.node_id, self.faults, self._send_raw, settings.rated_torque_mnm
        )
        self.dictionary.live = self._live
        self.dictionary.written = self._on_written
        self.encoder = settings.encoder
        self.state = State.NOT_READY_TO_SWITCH_ON
        self.nmt = co.BOOTUP
        self.error_code = 0
        self.applied = 0  # per mille of the rated torque, after the limits
        self.target = 0  # per mille, as the last RPDO asked
        self.controlword = 0
        self.mode = 0
        self.counts = 0
        self.velocity = 0.0  # the drive's own estimate, rad/s at the load
        self.warnings = 0  # statusword bits beside the state's (internal limit, following error)
        self._pending_rpdo: bytes | None = None
        self._last_sync: float | None = None
        self._next_heartbeat = 0.0
        self._controller_seen: float | None = None  # the consumer watches from the first beat
        self._held: list[tuple[int, bytes]] = []  # delayed TPDOs, sent at the next SYNC
        self._timed_done: set[str] = set()
        self._rpdo: Rpdo | None = None
        self._tpdos: list[Tpdo] = []
        # Settings the cycle reads, kept from the dictionary (re-read at a reset, updated on
        # each write the rules let through): a dictionary lookup a SYNC would cost more than
        # the rest of the drive's cycle.
        self._heartbeat_ms = 0
        self._consumer = (0, 0)  # (node id, ms) of 0x1016:1
        self._most = 32767  # 0x6072, per mille
        self._error = can.Message(is_error_frame=True)
        self._boot()

    # -- the bus -------------------------------------------------------------------------------
    def _send_raw(self, can_id: int, data: bytes) -> None:
        if self.faults.never_answers:
            return
        self.bus.send(can.Message(arbitration_id=can_id, data=data, is_extended_id=False))

    def service(self) -> None:
        """Handle every frame already waiting (lockstep: called by the driver's pump)."""
        recv = self.bus.recv
        msg = recv(0.0)
        while msg is not None:
            self.handle(msg)
            msg = recv(0.0)

    def serve_forever(self, stop: threading.Event, poll_s: float = 0.005) -> None:
        """Real time: answer frames until `stop` is set, and beat while no SYNC comes."""
        while not stop.is_set():
            try:
                msg = self.bus.recv(poll_s)
            except can.CanError:  # a frame the interface could not unpack: not ours to die of
                self.counters.bus_errors += 1
                continue
            if msg is not None:
                self.handle(msg)
            if self._last_sync is None or self.now() - self._last_sync > 0.1:
                self._heartbeat(self.now())  # bring-up, or a master that stopped its SYNCs

    def handle(self, msg: can.Message) -> None:
        if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id:
            self.counters.unknown_frames += 1
            return
        fid = msg.arbitration_id
        data = payload(msg)
        nid = self.node_id
        if fid == co.SYNC_ID:
            self._on_sync()
        elif fid == co.NMT_ID:
            self._on_nmt(data)
        elif fid == co.SDO_RX_BASE + nid:
            self.counters.sdo_requests += 1
            if len(data) == 8:
                self.dictionary.on_sdo_request(data)
        elif self._rpdo is not None and fid == self._rpdo.cob_id:
            self._pending_rpdo = bytes(data)
        elif fid == co.HEARTBEAT_BASE + self._consumer[0]:
            self._controller_seen = self.now()
        else:
            self.counters.unknown_frames += 1

    # -- NMT -------------------------------------------------------------------------------------
    def _boot(self, node: bool = True) -> None:
        """Power-on or a reset: the dictionary back to its values, boot-up, pre-operational."""
        self.dictionary.reset(communication_only=not node)
        self.dictionary.operational = False
        if node:
            self.state = State.SWITCH_ON_DISABLED  # not ready to switch on passes at once
            self.applied = self.target = 0
            self.error_code = 0
        self._rpdo, self._tpdos = None, []
        self._controller_seen = None
        self._reload()
        self._send_raw(co.HEARTBEAT_BASE + self.node_id, bytes((co.BOOTUP,)))
        self.nmt = co.PRE_OPERATIONAL

    def _on_nmt(self, data: bytes | bytearray) -> None:
        if len(data) != 2 or data[1] not in (0, self.node_id):
            return
        self.counters.nmt_commands += 1
        command = data[0]
        if command == co.NMT_START:
            self.nmt = co.OPERATIONAL
            self.dictionary.operational = True
            self._read_mapping()
        elif command == co.NMT_STOP:
            self.nmt = co.STOPPED
            self.dictionary.operational = False
        elif command == co.NMT_PRE_OPERATIONAL:
            self.nmt = co.PRE_OPERATIONAL
            self.dictionary.operational = False
        elif command in (co.NMT_RESET_NODE, co.NMT_RESET_COMMUNICATION):
            self._boot(node=command == co.NMT_RESET_NODE)

    def _read_mapping(self) -> None:
        """The PDOs as the master left them in the dictionary, read once at NMT start, each
        compiled into a struct of its entries."""
        d = self.dictionary
        rpdo = d.pdo(0x1400)
        self._rpdo = Rpdo(rpdo[0], rpdo[2]) if rpdo is not None else None
        self._tpdos = [Tpdo(*t) for n in range(4) if (t := d.pdo(0x1800 + n)) is not None]
        self._reload()

    def _heartbeat(self, t: float) -> None:
        ms = self._heartbeat_ms
        stops = self.faults.heartbeat_stops_at_s
        if ms <= 0 or t < self._next_heartbeat or (stops is not None and t >= stops):
            return
        self._next_heartbeat = max(self._next_heartbeat + ms / 1000.0, t)
        self._send_raw(co.HEARTBEAT_BASE + self.node_id, bytes((self.nmt,)))

    # -- the cycle -------------------------------------------------------------------------------
    def _on_sync(self) -> None:
        s = self.settings
        self.counters.syncs += 1
        t = self.now()
        last = self._last_sync
        dt = 0.0 if last is None else (s.period_s if s.lockstep else t - last)
        self._last_sync = t
        self._timed_faults(t)
        self._watch_controller(t)
        plant = self.plant
        if dt > 0.0:
            n = s.substeps if s.lockstep else max(1, round(s.substeps * dt / s.period_s))
            plant.advance(self._load_torque() * s.motor_sign, dt, n)
        if self.plant_sink is not None:
            self.plant_sink.push(
                t, plant.velocity, plant.friction_force, self._load_torque(), plant.position
            )
        self.counts, self.velocity = self.encoder.sample(t, dt, plant.position, plant.velocity)
        if self.nmt == co.OPERATIONAL:
            self._send_tpdos()
            self._apply_rpdo()
        self._heartbeat(t)

    def _load_torque(self) -> float:
        """The torque the motor applies at the load, N·m (through the gear, saturated)."""
        rated = self.dictionary.rated_torque_mnm / 1000.0
        torque = self.applied / 1000.0 * rated * self.settings.gear_ratio
        limit = self.settings.amplifier_limit
        return limit if torque > limit else (-limit if torque < -limit else torque)

    def _velocity_units(self) -> int:
        v = self.velocity
        if self.settings.velocity_unit == "rpm":
            return round(v * self.settings.gear_ratio * 60.0 / (2.0 * math.pi))
        return round(v * self.encoder.counts_per_rad)

    def _on_written(self, index: int, subindex: int, value: object) -> None:
        if not isinstance(value, int):
            return
        if index == 0x6060:
            self.mode = value  # the display follows at once
        elif index == 0x1017:
            self._heartbeat_ms = value
        elif index == 0x1016 and subindex == 1:
            self._consumer = ((value >> 16) & 0x7F, value & 0xFFFF)
        elif index == 0x6072:
            self._most = value
        elif index == 0x6076 and value > 0:
            self.dictionary.rated_torque_mnm = float(value)  # the motor data, as set

    def _reload(self) -> None:
        """The cycle's settings from the dictionary as it now is."""
        d = self.dictionary
        self._heartbeat_ms = int(d.value(0x1017, 0)) if d.has(0x1017) else 0
        entry = int(d.value(0x1016, 1)) if d.has(0x1016, 1) else 0
        self._consumer = ((entry >> 16) & 0x7F, entry & 0xFFFF)
        self._most = int(d.value(0x6072, 0)) if d.has(0x6072) else 32767
        self.mode = int(d.value(0x6060, 0)) if d.has(0x6060) else 0

    def _live(self, index: int, subindex: int) -> int | None:
        """What an SDO read of a process value gives: the drive's own, now."""
        at = LIVE.get((index << 8) | subindex)
        return self._values()[at] if at is not None else None

    def _values(self) -> tuple[int, ...]:
        """The process values, in the order LIVE names them, as the objects' types hold them."""
        statusword = co.STATUSWORD[self.state] | co.SW_REMOTE | self.warnings
        if self.state == State.OPERATION_ENABLED and self.mode == co.MODE_CST:
            statusword |= co.SW_FOLLOWS_COMMAND
        counts = (self.counts + (1 << 31)) % (1 << 32) - (1 << 31)  # INT32 wraps
        velocity = max(-(1 << 31), min((1 << 31) - 1, self._velocity_units()))
        return (statusword, counts, self.applied, velocity, self.error_code, self.mode)

    def _send_tpdos(self) -> None:
        faults = self.bus_faults
        held, self._held = self._held, []
        for cob_id, data in held:
            self._send_raw(cob_id, data)
        if faults.any_random and faults.error_frame():
            self.bus.send(self._error)
        values = self._values()
        silent = self.faults.never_answers
        send = self.bus.send
        for tpdo in self._tpdos:
            kind = tpdo.kind
            if not 1 <= kind <= 240 or self.counters.syncs % kind or silent:
                continue  # not synchronous, or not this SYNC
            data = tpdo.pack(values)
            if faults.any_random:
                # A frame corrupted on the wire is one CAN's own CRC discards: never delivered.
                if faults.drop() or faults.corrupt(data) != data:
                    continue
                if faults.delay():
                    self._held.append((tpdo.cob_id, data))
                    continue
                if faults.duplicate():
                    self._send_raw(tpdo.cob_id, data)
            set_payload(tpdo.frame, data)
            send(tpdo.frame)

    def _apply_rpdo(self) -> None:
        data, self._pending_rpdo = self._pending_rpdo, None
        if data is None or self._rpdo is None:
            return
        values = self._rpdo.unpack(data)
        if values is None:
            self.counters.bad_rpdos += 1
            return
        self.counters.rpdos += 1
        controlword, target = values
        if controlword < 0:
            controlword = self.controlword  # not mapped: as it was
        rising = controlword & co.CW_FAULT_RESET and not self.controlword & co.CW_FAULT_RESET
        self.controlword = controlword
        if self.state == State.FAULT:
            if rising:
                self.state = State.SWITCH_ON_DISABLED
                self.error_code = 0
                self.warnings = 0
                self.counters.fault_resets += 1
                self._emergency(0x0000)  # error reset
        elif self.state == State.QUICK_STOP_ACTIVE:
            self.state = State.SWITCH_ON_DISABLED  # CST: the torque is off, the stop is done
        elif self.state != State.FAULT_REACTION_ACTIVE:
            self.state = co.step(self.state, co.command_of(controlword))
        if self.state == State.FAULT_REACTION_ACTIVE:
            self.state = State.FAULT
        if target != 0 and self.state != State.OPERATION_ENABLED:
            self.counters.unsafe_commands += 1
        self.target = target
        if self.state == State.OPERATION_ENABLED and self.mode == co.MODE_CST:
            most = self._most
            self.applied = max(-most, min(most, target))
            if self.applied != target:
                self.warnings |= co.SW_INTERNAL_LIMIT
            elif not self._timed("internal limit", self.faults.internal_limit_at_s):
                self.warnings &= ~co.SW_INTERNAL_LIMIT
        else:
            self.applied = 0

    # -- faults ------------------------------------------------------------------------------------
    def _emergency(self, code: int) -> None:
        self.counters.emergencies += 1
        register = 0x01 if code else 0x00
        if code & 0xFF00 == 0x8100:
            register |= 0x10  # communication
        elif code & 0xF000 == 0x2000:
            register |= 0x02  # current
        self._send_raw(co.EMCY_BASE + self.node_id, co.emergency_frame(code, register))

    def _fault(self, code: int, emcy: bool = True) -> None:
        if self.state in (State.FAULT, State.FAULT_REACTION_ACTIVE):
            return
        self.error_code = code
        self.state = State.FAULT_REACTION_ACTIVE
        self.applied = 0
        if emcy:
            self._emergency(code)

    def _timed(self, name: str, at: float | None) -> bool:
        return at is not None and self._last_sync is not None and self._last_sync >= at

    def _timed_faults(self, t: float) -> None:
        f = self.faults
        once = self._timed_done
        if f.emcy_at_s is not None and t >= f.emcy_at_s and "emcy" not in once:
            once.add("emcy")
            self._fault(f.emcy_code)
        if (
            f.following_error_at_s is not None
            and t >= f.following_error_at_s
            and ("following" not in once)
        ):
            once.add("following")
            self.warnings |= co.SW_FOLLOWING_ERROR
            self._fault(co.FOLLOWING_ERROR)
        at = f.statusword_fault_at_s
        if at is not None and t >= at and "statusword" not in once:
            once.add("statusword")
            self._fault(f.statusword_fault_code, emcy=False)
        if f.internal_limit_at_s is not None and t >= f.internal_limit_at_s:
            self.warnings |= co.SW_INTERNAL_LIMIT
        if f.bootup_at_s is not None and t >= f.bootup_at_s and "bootup" not in once:
            once.add("bootup")
            self._boot(node=True)

    def _watch_controller(self, t: float) -> None:
        """The heartbeat consumer: 0x1016 sub 1 (node id << 16 | ms), from the first beat."""
        seen, ms = self._controller_seen, self._consumer[1]
        if self.faults.no_heartbeat_consumer or seen is None or not ms:
            return
        if t - seen > ms / 1000.0 and self.state not in (State.FAULT, State.FAULT_REACTION_ACTIVE):
            self.counters.watchdog_trips += 1
            self._fault(co.HEARTBEAT_ERROR)
