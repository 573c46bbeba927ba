"""SDO and NMT for bring-up, through the `canopen` library on the driver's own bus: a network
that counts and logs what set-up puts on the wire (pumped, the answers are dispatched inside
the send), and the dictionary access every step uses: read, write and read back, what the
dictionary has and lets be written. A refusal is one line naming the object, the value and the
abort code's meaning, with nothing enabled."""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Callable
from typing import Any

import can
import canopen
from canopen import SdoAbortedError, SdoCommunicationError

from drivers.cia402_found import BringUp
from rtctl.config.cia402_settings import Cia402Config
from rtctl.core.hal import BackendSinks
from rtctl.errors import HardwareError
from rtctl.protocol import cia402 as co
from rtctl.protocol.busload import frame_bits

# canopen logs what bring-up reports itself (an SDO timeout and its abort): with no handler of
# the application's, Python's last resort would print it to stderr beside rtctl's own line.
logging.getLogger("canopen").addHandler(logging.NullHandler())

NOTIFIER_CYCLE_S = 0.02  # how long stopping the set-up's Notifier may take


class SetupNetwork(canopen.Network):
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


class SetupListener(can.Listener):
    """The Notifier's listener on a real bus: what it reads is counted, logged, dispatched."""

    def __init__(self, network: SetupNetwork) -> None:
        self.network = network

    def on_message_received(self, msg: can.Message) -> None:
        with contextlib.suppress(Exception):  # nothing on the bus may crash set-up's reader
            self.network.received(msg)

    def stop(self) -> None:
        pass


class SdoAccess:
    """The drive's dictionary as bring-up reaches it: what the EDS says it has, and SDO to it.
    Every step is an event (`result.steps` and the sinks)."""

    od: Any
    node: canopen.RemoteNode
    network: SetupNetwork
    cfg: Cia402Config
    result: BringUp
    sinks: BackendSinks
    now: Callable[[], float]

    def event(self, message: str, level: str = "info") -> None:
        self.result.steps.append(message)
        self.sinks.event(self.now(), level, "bring-up", message)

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
