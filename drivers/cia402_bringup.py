"""Bringing a CiA 402 drive up, with the `canopen` library on the driver's own bus: find the
node, check its device type and identity, reset its communication, configure it by SDO
(cyclic synchronous torque, the interpolation and communication periods, the heartbeats both
ways), map the PDOs, read everything back and compare, then start it.

Every step is an event with what was written and what was read back; an SDO abort is one
line naming the object, the value and the abort code's meaning, with nothing enabled. The
drive's dictionary (its EDS or DCF) is checked first, before any frame: a dictionary without
what cyclic synchronous torque needs is refused naming the object.

The steps are here; SDO and NMT are drivers/cia402_sdo.py, the period and PDO mapping
drivers/cia402_cycle_setup.py, what was found drivers/cia402_found.py. Set-up may be slow and
library-driven; the cycle is not (drivers/cia402_drive.py). In lockstep
the simulated drive answers each request inside the send (the driver's pump), so set-up is
single-threaded and reproducible; on a real bus (or the simulated drive in its own thread) a
python-can Notifier reads the bus during set-up and is stopped after, leaving the bus to the
cycle alone.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

import can
import canopen

from drivers.cia402_cycle_setup import CycleSetup
from drivers.cia402_found import BringUp, report
from drivers.cia402_sdo import NOTIFIER_CYCLE_S, SetupListener, SetupNetwork
from rtctl.config.hardware import DriverSettings
from rtctl.core.hal import BackendSinks
from rtctl.errors import HardwareError
from rtctl.protocol import cia402 as co
from rtctl.protocol.cia402_eds import load_dictionary

__all__ = ["BringUp", "Cia402BringUp", "report"]

# What cyclic synchronous torque needs of a dictionary (beyond the PDOs' own objects).
REQUIRED = {
    0x6040: "controlword",
    0x6041: "statusword",
    0x6060: "modes of operation",
    0x6061: "modes of operation display",
    0x6064: "position actual value",
    0x6071: "target torque (it cannot run cyclic synchronous torque without it)",
}


class Cia402BringUp(CycleSetup):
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
        self.od, node_id = load_dictionary(self.cfg.eds, self.cfg.node_id)
        self.result = BringUp(node_id)
        self.network = SetupNetwork(bus, pump, log)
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

    # -- the steps -----------------------------------------------------------------------------
    def run(self) -> BringUp:
        start = time.perf_counter()
        notifier = None
        if self.network.pump is None:
            listener = SetupListener(self.network)
            notifier = can.Notifier(self.network.wire, [listener], NOTIFIER_CYCLE_S)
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
