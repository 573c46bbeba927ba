"""Bringing a CiA 402 drive up, with the `canopen` library on the driver's own bus: find the
node, check its device type and identity, reset its communication, configure it by SDO
(cyclic synchronous torque, the interpolation and communication periods, the heartbeats both
ways), map the PDOs, read everything back and compare, then start it.

Every step is an event with what was written and what was read back; an SDO abort is one
line naming the object, the value and the abort code's meaning, with nothing enabled. The
drive's dictionary (its EDS or DCF) is checked first, before any frame: a dictionary without
what cyclic synchronous torque needs is refused naming the object.

Set-up may be slow and library-driven; the cycle is not (drivers/cia402_drive.py). In lockstep
the simulated drive answers each request inside the send (the driver's pump), so set-up is
single-threaded and reproducible; on a real bus (or the simulated drive in its own thread) a
python-can Notifier reads the bus during set-up and is stopped after, leaving the bus to the
cycle alone.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Final

import can
import canopen
from canopen import SdoAbortedError, SdoCommunicationError

from rtctl.config.hardware import DriverSettings
from rtctl.core.hal import BackendSinks, BringUpStep
from rtctl.errors import HardwareError
from rtctl.protocol import cia402 as co
from rtctl.protocol.busload import frame_bits

# canopen logs what bring-up reports itself (an SDO timeout and its abort): with no handler of
# the application's, Python's last resort would print it to stderr beside rtctl's own line.
logging.getLogger("canopen").addHandler(logging.NullHandler())

# What cyclic synchronous torque needs of a dictionary (beyond the PDOs' own objects).
REQUIRED = {
    0x6040: "controlword",
    0x6041: "statusword",
    0x6060: "modes of operation",
    0x6061: "modes of operation display",
    0x6064: "position actual value",
    0x6071: "target torque (it cannot run cyclic synchronous torque without it)",
}
NOTIFIER_CYCLE_S = 0.02  # how long stopping the set-up's Notifier may take


class _Network(canopen.Network):
    """canopen's network on the driver's bus, counting what set-up puts on the wire. With a
    pump, what a frame sent brings back is dispatched before the send returns."""

    def __init__(
        self,
        bus: can.BusABC,
        pump: Callable[[], None] | None,
        log: Callable[[can.Message, int], None],
    ) -> None:
        super().__init__(bus)
        self.wire = bus  # the bus, never None here (canopen's own attribute may be)
        self.pump = pump
        self.log = log
        self.frames = 0
        self.bits = 0

    def send_message(self, can_id: int, data: Any, remote: bool = False) -> None:
        payload = bytes(data)
        self.frames += 1
        self.bits += frame_bits(len(payload), False)
        self.wire.send(can.Message(arbitration_id=can_id, data=payload, is_extended_id=False))
        self.log(can.Message(arbitration_id=can_id, data=payload, is_extended_id=False), 0)
        if self.pump is not None:
            self.pump()
            self.drain()

    def drain(self) -> None:
        """Dispatch what has arrived (pumped set-up)."""
        msg = self.wire.recv(0.0)
        while msg is not None:
            self.received(msg)
            msg = self.wire.recv(0.0)

    def received(self, msg: can.Message) -> None:
        self.frames += 1
        self.bits += frame_bits(msg.dlc, False)
        self.log(msg, 1)
        if not (msg.is_error_frame or msg.is_remote_frame):
            self.notify(msg.arbitration_id, msg.data, msg.timestamp)


class _Counting(can.Listener):
    """The Notifier's listener on a real bus: what it reads is counted, logged, dispatched."""

    def __init__(self, network: _Network) -> None:
        self.network = network

    def on_message_received(self, msg: can.Message) -> None:
        with contextlib.suppress(Exception):  # nothing on the bus may crash set-up's reader
            self.network.received(msg)

    def stop(self) -> None:
        pass


@dataclass
class BringUp:
    """What bring-up found, set and read back: the cycle is built from it."""

    node_id: int
    device_type: int = 0
    identity: dict[str, int] = field(default_factory=dict)
    supported_modes: int | None = None
    rated_torque_mnm: float = 0.0
    max_torque_permille: int = 32767
    rpdo: co.PdoCodec | None = None
    tpdos: tuple[co.PdoCodec, ...] = ()
    heartbeat_producer_ms: int = 0
    heartbeat_consumer: bool = False
    steps: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)  # what the drive lacked and how it was met
    frames: int = 0
    bits: int = 0
    wall_s: float = 0.0
    stage: str = ""  # the check line of the step under way (LINES)
    done: list[str] = field(default_factory=list)  # each step's line, as each completed
    found: dict[str, str] = field(default_factory=dict)  # a line's findings, in words

    def bus_seconds(self, bitrate: int) -> float:
        """The set-up's frames at the bitrate: what it cost the bus."""
        return self.bits / bitrate


# The lines `rtctl check` shows of a bring-up, in its order, and on failure what to look at.
LINES: Final = {
    "dictionary": "cia402.eds: the drive's own EDS or DCF, from its vendor",
    "node": "the drive's power, its node id (cia402.node_id), can.bitrate and the termination "
    "(120 Ω at both ends)",
    "identity": "cia402.node_id: the node that answers there is no CiA 402 drive",
    "modes": "the drive's firmware: cyclic synchronous torque (mode 10) is an option on some",
    "mapping": "the object and abort code named, against the drive's manual on its PDOs "
    "(cia402.rpdo, cia402.tpdos)",
    "bring-up": "the object named, against the drive's manual",
}


def report(result: BringUp, error: str | None) -> list[BringUpStep]:
    """The bring-up as check lines: each line whose steps all completed passes with what was
    found; the line whose step failed fails with the error; lines not reached are left out."""
    steps = []
    for line, hint in LINES.items():
        if error is not None and line == result.stage:
            # an error that says what to look at already needs no second hint
            steps.append(BringUpStep(line, False, error, "" if "look at" in error else hint))
        elif line in result.done and (error is None or line != "bring-up"):
            steps.append(BringUpStep(line, True, result.found.get(line, "done")))
    return steps


class Cia402BringUp:
    def __init__(
        self,
        bus: can.BusABC,
        settings: DriverSettings,
        now: Callable[[], float],
        sinks: BackendSinks,
        pump: Callable[[], None] | None,
        log: Callable[[can.Message, int], None],
    ) -> None:
        self.settings = settings
        self.cfg = settings.cia402
        self.now = now
        self.sinks = sinks
        self.od, node_id = co.load_dictionary(self.cfg.eds, self.cfg.node_id)
        self.result = BringUp(node_id)
        self.network = _Network(bus, pump, log)
        self.node = canopen.RemoteNode(node_id, self.od)
        self.node.sdo.RESPONSE_TIMEOUT = self.cfg.sdo_timeout_s
        self.network.add_node(self.node)
        self._heard: list[int] = []  # the drive's heartbeat states, boot-ups included
        self._beat = threading.Event()
        self.tpdo_layout = self.cfg.tpdos  # less what the dictionary lacks (check_dictionary)
        self.network.subscribe(co.HEARTBEAT_BASE + node_id, self._on_heartbeat)

    def _on_heartbeat(self, can_id: int, data: bytearray, timestamp: float) -> None:
        if data:
            self._heard.append(data[0])
            self._beat.set()

    def event(self, message: str, level: str = "info") -> None:
        self.result.steps.append(message)
        self.sinks.event(self.now(), level, "bring-up", message)

    # -- the steps -----------------------------------------------------------------------------
    def run(self) -> BringUp:
        start = time.perf_counter()
        notifier = None
        if self.network.pump is None:
            notifier = can.Notifier(self.network.wire, [_Counting(self.network)], NOTIFIER_CYCLE_S)
        steps = (
            ("dictionary", self.check_dictionary),
            ("node", self.find_node),
            ("identity", self.identify),
            ("bring-up", self.reset_communication),
            ("modes", self.configure_mode),
            ("bring-up", self.configure_periods),
            ("bring-up", self.configure_heartbeats),
            ("bring-up", self.read_torque_scale),
            ("mapping", self.map_pdos),
            ("bring-up", self.start),
        )
        r = self.result
        try:
            for line, step in steps:
                r.stage = line
                step()
                r.done.append(line)
        finally:
            if notifier is not None:
                notifier.stop(timeout=1.0)
            self.network.unsubscribe(co.HEARTBEAT_BASE + self.result.node_id)
            r.frames, r.bits = self.network.frames, self.network.bits
            r.wall_s = time.perf_counter() - start
        bus_ms = 1e3 * r.bus_seconds(self._bitrate())
        cost = (
            f"{r.frames} frames, {r.bits} bits ({bus_ms:.1f} ms of the bus at "
            f"{self._bitrate()} bit/s), {1e3 * r.wall_s:.0f} ms of wall time"
        )
        r.found["bring-up"] = f"{cost}; {r.found.get('bring-up', 'operational')}"
        self.event(f"done: {cost}")
        return r

    def _bitrate(self) -> int:
        return self.settings.can.bitrate

    def check_dictionary(self) -> None:
        for index, name in REQUIRED.items():
            if index not in self.od:
                raise HardwareError(
                    f"the drive's dictionary ({self._source()}) has no 0x{index:04X} ({name}); "
                    "nothing was sent"
                )
        for name in self.cfg.rpdo:
            obj = co.OBJECTS[name]
            if obj.index not in self.od:
                raise HardwareError(
                    f"the drive's dictionary ({self._source()}) has no {obj.code} ({name}); "
                    "nothing was sent"
                )
        layout = []
        for tpdo in self.cfg.tpdos:
            kept = []
            for name in tpdo:
                if co.OBJECTS[name].index in self.od:
                    kept.append(name)
                else:  # statusword and position are REQUIRED above: only the optional ones
                    self.note(
                        f"the dictionary has no {co.OBJECTS[name].code} ({name}): not mapped, "
                        "the cycle does without it"
                    )
            if kept:
                layout.append(tuple(kept))
        self.tpdo_layout = tuple(layout)
        self.event(f"dictionary {self._source()}: the objects cyclic synchronous torque needs")
        mapped = {name for tpdo in layout for name in tpdo}
        dropped = [n for tpdo in self.cfg.tpdos for n in tpdo if n not in mapped]
        self.result.found["dictionary"] = (
            f"{self._source()}: every object cyclic synchronous torque needs"
            + (f"; lacks {', '.join(dropped)} (not mapped)" if dropped else "")
        )

    def _source(self) -> str:
        return str(self.cfg.eds) if self.cfg.eds else "rtctl's own"

    def find_node(self) -> None:
        nid = self.result.node_id
        try:
            self.read(0x1000, 0, "device type")
        except HardwareError:
            heard = f" (heard its heartbeat: {self._heard[-1]:#04x})" if self._heard else ""
            raise HardwareError(
                f"no CANopen node {nid} answers SDO on {self.settings.can.interface} "
                f"{self.settings.can.channel}{heard}: look at the drive's power, its node id "
                f"(cia402.node_id), the bitrate and the termination"
            ) from None
        heard = ", its heartbeat heard" if self._heard else ""
        self.result.found["node"] = f"node {nid} answers SDO{heard}"

    def identify(self) -> None:
        device_type = int(self.read(0x1000, 0, "device type"))
        self.result.device_type = device_type
        profile = device_type & 0xFFFF
        if profile != co.DEVICE_PROFILE:
            raise HardwareError(
                f"node {self.result.node_id}'s device type 0x{device_type:08X} names profile "
                f"{profile}, not CiA 402: it is no drive rtctl can run"
            )
        names = ("vendor_id", "product_code", "revision", "serial")
        for sub, name in enumerate(names, start=1):
            if self._has(0x1018, sub):
                self.result.identity[name] = int(self.read(0x1018, sub, f"identity: {name}"))
        ident = ", ".join(f"{k} 0x{v:08X}" for k, v in self.result.identity.items())
        found = f"device type 0x{device_type:08X} (CiA 402); identity {ident or 'not given'}"
        self.result.found["identity"] = found
        self.event(found)

    def reset_communication(self) -> None:
        self._heard.clear()
        self._beat.clear()
        self.send_nmt(co.NMT_RESET_COMMUNICATION, "reset communication")
        deadline = time.monotonic() + self.cfg.bootup_timeout_s
        while co.BOOTUP not in self._heard and time.monotonic() < deadline:
            if self.network.pump is not None:
                break  # a pumped drive has answered already or never will
            self._beat.wait(0.01)
        if co.BOOTUP in self._heard:
            self.event("boot-up heard: pre-operational")
        else:
            # Some drives send no boot-up on a communication reset: one that answers SDO is up.
            self.read(0x1000, 0, "device type")
            self.event(
                "no boot-up heard after the reset; the drive answers SDO: going on", "warning"
            )

    def configure_mode(self) -> None:
        if self._has(0x6502):
            modes = int(self.read(0x6502, 0, "supported drive modes"))
            self.result.supported_modes = modes
            if not modes & (1 << (co.MODE_CST - 1)):
                named = ", ".join(co.MODE_NAMES[m] for m in co.supported_modes(modes)) or "none"
                raise HardwareError(
                    f"the drive does not support cyclic synchronous torque: 0x6502 = 0x{modes:08X} "
                    f"({named}); nothing was enabled"
                )
            named = ", ".join(co.MODE_NAMES[m] for m in co.supported_modes(modes))
            supported = f"0x6502 = 0x{modes:08X} ({named})"
        else:
            self.result.notes.append("no 0x6502: the drive does not say which modes it supports")
            supported = "no 0x6502 (the drive does not say which modes it supports)"
        self.write(0x6060, 0, co.MODE_CST, "modes of operation (cyclic synchronous torque)")
        shown = int(self.read(0x6061, 0, "modes of operation display"))
        if shown != co.MODE_CST:
            raise HardwareError(
                f"the drive shows mode {shown} in 0x6061 after 0x6060 = {co.MODE_CST}: "
                "it did not take cyclic synchronous torque; nothing was enabled"
            )
        self.result.found["modes"] = f"{supported}; 0x6061 shows {co.MODE_CST} after 0x6060 = 10"

    def configure_periods(self) -> None:
        period = self.settings.period_s
        if self._has(0x60C2, 1) and self._has(0x60C2, 2):
            self._configure_interpolation(period)
        else:
            self.result.notes.append("no 0x60C2: the drive takes its cycle from the SYNCs")
        if self._has(0x1006) and self._writable(0x1006):
            self.write(0x1006, 0, round(period * 1e6), "communication cycle period (µs)")
        else:
            self.note("no 0x1006 (communication cycle period): not set, the SYNCs pace the drive")
        if self._has(0x1005):
            sync = int(self.read(0x1005, 0, "SYNC COB-ID"))
            if sync & 0x7FF != co.SYNC_ID:
                if not self._writable(0x1005):
                    raise HardwareError(
                        f"the drive's SYNC COB-ID 0x1005 = 0x{sync:08X} is read-only and not 0x080"
                    )
                self.write(0x1005, 0, co.SYNC_ID, "SYNC COB-ID")
            elif not self._writable(0x1005):
                self.note("0x1005 (SYNC COB-ID) is read-only: it is 0x080 already")

    def _configure_interpolation(self, period: float) -> None:
        """0x60C2 = the period; an index the drive fixes (read-only) is read and kept to."""
        if self._writable(0x60C2, 2):
            value, index = self._interpolation(period)
            self.write(0x60C2, 1, value, "interpolation time period value")
            self.write(0x60C2, 2, index, "interpolation time index")
            return
        index = int(self.read(0x60C2, 2, "interpolation time index (read-only)"))
        units = period / 10.0**index
        if abs(units - round(units)) > 1e-6 or not 1 <= round(units) <= 255:
            raise HardwareError(
                f"the drive fixes 0x60C2's index at {index} (read-only): {period * 1e3:g} ms is "
                "no whole number of its units; run at a rate it allows"
            )
        self.note(f"0x60C2:2 (interpolation time index) is read-only: kept at {index}")
        self.write(0x60C2, 1, round(units), "interpolation time period value")

    def _interpolation(self, period: float) -> tuple[int, int]:
        """0x60C2's (value, index) for the period, within what the dictionary allows."""
        value_var, index_var = self.od[0x60C2][1], self.od[0x60C2][2]
        tried = []
        for index in (-3, -4, -5, -6):
            value = period / 10.0**index
            if abs(value - round(value)) > 1e-6 or not 1 <= round(value) <= 255:
                continue
            tried.append((round(value), index))
            fits_value = (value_var.min is None or round(value) >= value_var.min) and (
                value_var.max is None or round(value) <= value_var.max
            )
            fits_index = (index_var.min is None or index >= index_var.min) and (
                index_var.max is None or index <= index_var.max
            )
            if fits_value and fits_index:
                return round(value), index
        lows = f"{value_var.min}..{value_var.max} × 10^{index_var.min}..{index_var.max} s"
        raise HardwareError(
            f"the drive's 0x60C2 allows {lows}: no interpolation period of {period * 1e3:g} ms "
            f"(tried {tried}); run at a rate it allows"
        )

    def configure_heartbeats(self) -> None:
        cfg = self.cfg
        if self._has(0x1017):
            self.write(0x1017, 0, cfg.heartbeat_producer_ms, "producer heartbeat time (ms)")
            self.result.heartbeat_producer_ms = cfg.heartbeat_producer_ms
        else:
            self.note("no 0x1017: the drive produces no heartbeat; only lost TPDOs show it gone")
        if cfg.heartbeat_consumer_ms and self._has(0x1016, 1):
            entry = (cfg.controller_node_id << 16) | cfg.heartbeat_consumer_ms
            self.write(0x1016, 1, entry, "consumer heartbeat time (the controller's)")
            self.result.heartbeat_consumer = True
        elif cfg.heartbeat_consumer_ms:
            self.note(
                "no 0x1016: the drive cannot watch the controller's heartbeat; a controller "
                "that dies leaves its last torque applied until the drive's own limits act"
            )

    def read_torque_scale(self) -> None:
        configured = self.cfg.rated_torque_mnm
        if configured is not None and self._has(0x6076):
            # The drive's per mille counts from its own 0x6076: the config's value is the
            # motor's, written where the drive lets it be, else it must agree.
            if self._writable(0x6076):
                self.write(0x6076, 0, round(configured), "motor rated torque (mN·m)")
                rated = float(round(configured))
            else:
                rated = float(self.read(0x6076, 0, "motor rated torque (mN·m, read-only)"))
                if abs(rated - configured) > 0.5:
                    raise HardwareError(
                        f"the drive's 0x6076 (motor rated torque) is read-only at {rated:g} "
                        f"mN·m, cia402.rated_torque_mnm says {configured:g}: its per mille "
                        "counts from the drive's; set the config to it, or to null"
                    )
        elif configured is not None:
            rated = float(configured)
            self.event(f"rated torque {rated:g} mN·m (cia402.rated_torque_mnm)")
        elif self._has(0x6076):
            rated = float(self.read(0x6076, 0, "motor rated torque (mN·m)"))
        else:
            raise HardwareError(
                "the drive has no 0x6076 (motor rated torque): set cia402.rated_torque_mnm, "
                "the torque its per mille counts from"
            )
        if rated <= 0:
            raise HardwareError(f"the drive's rated torque 0x6076 is {rated:g} mN·m")
        self.result.rated_torque_mnm = rated
        if self._has(0x6072):
            self.result.max_torque_permille = int(self.read(0x6072, 0, "max torque (per mille)"))

    def start(self) -> None:
        r, cfg = self.result, self.cfg
        self.send_nmt(co.NMT_START, "start (operational)")
        beat = f"heartbeat every {r.heartbeat_producer_ms} ms" if r.heartbeat_producer_ms else ""
        watch = (
            f"watching node {cfg.controller_node_id}'s at {cfg.heartbeat_consumer_ms} ms"
            if r.heartbeat_consumer
            else "not watching the controller's heartbeat"
        )
        facts = [
            beat or "no heartbeat",
            watch,
            f"rated torque {r.rated_torque_mnm:g} mN·m",
            "operational",
        ]
        if r.notes:
            facts.append(f"{len(r.notes)} adapted: {'; '.join(r.notes)}")
        r.found["bring-up"] = ", ".join(facts)

    def map_pdos(self) -> None:
        nid = self.result.node_id
        rpdo = tuple(co.OBJECTS[n].entry for n in self.cfg.rpdo)
        self.result.rpdo = self._map(0x1400, co.RPDO_BASE[0] + nid, rpdo, "RPDO1")
        tpdos = []
        for k, names in enumerate(self.tpdo_layout):
            entries = tuple(co.OBJECTS[n].entry for n in names)
            tpdos.append(self._map(0x1800 + k, co.TPDO_BASE[k] + nid, entries, f"TPDO{k + 1}"))
        self.result.tpdos = tuple(tpdos)
        pdos = [("RPDO1", self.result.rpdo)] + [(f"TPDO{k}", c) for k, c in enumerate(tpdos, 1)]
        self.result.found["mapping"] = (
            "; ".join(f"{name} 0x{c.cob_id:03X} {', '.join(c.names)}" for name, c in pdos)
            + ": read back as written, TPDOs on every SYNC"
        )
        for k in range(len(self.tpdo_layout), 4):
            self._switch_off(0x1800 + k, f"TPDO{k + 1}")
        for k in range(1, 4):
            self._switch_off(0x1400 + k, f"RPDO{k + 1}")

    def _map(
        self, communication: int, cob_id: int, entries: tuple[int, ...], name: str
    ) -> co.PdoCodec:
        mapping = communication + 0x200
        for index in (communication, mapping):
            if index not in self.od:
                raise HardwareError(f"the drive's dictionary has no 0x{index:04X} ({name})")
        current = int(self.read(communication, 1, f"{name} COB-ID"))
        extra = current & co.COB_NO_RTR if communication >= 0x1800 else 0
        rtr = co.COB_NO_RTR
        self.write(communication, 1, co.COB_INVALID | extra | cob_id, f"{name} COB-ID, off", rtr)
        self.write(mapping, 0, 0, f"{name} mapping count, 0")
        for k, entry in enumerate(entries, start=1):
            self.write(mapping, k, entry, f"{name} mapping entry {k}")
        self.write(mapping, 0, len(entries), f"{name} mapping count")
        self.write(communication, 2, co.SYNCHRONOUS, f"{name} transmission type (every SYNC)")
        self.write(communication, 1, extra | cob_id, f"{name} COB-ID, on", rtr)
        back = tuple(
            int(self.read(mapping, k, f"{name} entry {k}")) for k in range(1, len(entries) + 1)
        )
        count = int(self.read(mapping, 0, f"{name} count"))
        kind = int(self.read(communication, 2, f"{name} transmission type"))
        cob = int(self.read(communication, 1, f"{name} COB-ID")) & ~co.COB_NO_RTR
        if (back, count, kind, cob) != (entries, len(entries), co.SYNCHRONOUS, cob_id):
            raise HardwareError(
                f"{name} read back differs from what was written: entries "
                f"{[hex(e) for e in back]} (wrote {[hex(e) for e in entries]}), count {count}, "
                f"transmission type {kind}, COB-ID 0x{cob:X}"
            )
        codec = co.PdoCodec(cob_id, back)
        self.event(
            f"{name} 0x{cob_id:03X}: {', '.join(codec.names)} ({8 * codec.length} bits), every SYNC"
        )
        return codec

    def _switch_off(self, communication: int, name: str) -> None:
        if not self._has(communication, 1):
            return
        current = int(self.read(communication, 1, f"{name} COB-ID"))
        if current & co.COB_INVALID:
            return
        try:
            off = current | co.COB_INVALID
            self.write(communication, 1, off, f"{name} COB-ID, off (unused)", co.COB_NO_RTR)
        except HardwareError:
            self.note(f"{name} could not be switched off (0x{communication:04X}:1 refused)")

    # -- SDO and NMT -------------------------------------------------------------------------------
    def send_nmt(self, command: int, what: str) -> None:
        self.network.send_message(co.NMT_ID, bytes((command, self.result.node_id)))
        self.event(f"NMT {what}")

    def note(self, message: str) -> None:
        self.result.notes.append(message)
        self.event(message, "warning")

    def _has(self, index: int, subindex: int | None = None) -> bool:
        if index not in self.od:
            return False
        obj = self.od[index]
        return (
            subindex is None
            or isinstance(obj, canopen.objectdictionary.ODVariable)
            or subindex in obj
        )

    def _variable(self, index: int, subindex: int) -> Any:
        obj = self.od[index]
        return obj if isinstance(obj, canopen.objectdictionary.ODVariable) else obj[subindex]

    def _writable(self, index: int, subindex: int = 0) -> bool:
        return bool(self._variable(index, subindex).writable)

    def read(self, index: int, subindex: int, name: str) -> Any:
        try:
            if index in self.od:
                raw = self.node.sdo.upload(index, subindex)
                return self._variable(index, subindex).decode_raw(raw)
            return int.from_bytes(self.node.sdo.upload(index, subindex), "little")
        except SdoAbortedError as exc:
            raise HardwareError(
                f"reading 0x{index:04X}:{subindex} ({name}) was refused: "
                f"{co.describe_abort(exc.code)}; nothing was enabled"
            ) from None
        except SdoCommunicationError:
            raise HardwareError(
                f"reading 0x{index:04X}:{subindex} ({name}): no answer in "
                f"{self.cfg.sdo_timeout_s:g} s (cia402.sdo_timeout_s); nothing was enabled"
            ) from None

    def write(self, index: int, subindex: int, value: int, name: str, ignore: int = 0) -> None:
        """Write, read back and compare (bits in `ignore` may read back either way: a PDO's
        no-RTR bit, which some drives set themselves)."""
        var = self._variable(index, subindex)
        try:
            self.node.sdo.download(index, subindex, var.encode_raw(value))
        except SdoAbortedError as exc:
            raise HardwareError(
                f"writing 0x{index:04X}:{subindex} ({name}) = {value:#x} was refused: "
                f"{co.describe_abort(exc.code)}; nothing was enabled"
            ) from None
        except SdoCommunicationError:
            raise HardwareError(
                f"writing 0x{index:04X}:{subindex} ({name}): no answer in "
                f"{self.cfg.sdo_timeout_s:g} s (cia402.sdo_timeout_s); nothing was enabled"
            ) from None
        back = self.read(index, subindex, name) if var.readable else value
        if back & ~ignore != value & ~ignore:
            raise HardwareError(
                f"0x{index:04X}:{subindex} ({name}) reads back {back:#x} after writing {value:#x}"
            )
        self.event(f"wrote 0x{index:04X}:{subindex} {name} = {value:#x}, read back {back:#x}")
