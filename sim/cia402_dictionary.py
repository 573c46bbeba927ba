"""The simulated CiA 402 drive's object dictionary and its SDO server.

The dictionary is loaded from an EDS or DCF with the `canopen` library (the project's own for
the simulated drive, or a vendor's), and canopen's `LocalNode` serves SDO requests over it:
expedited and segmented transfers, and the standard aborts for an object or sub-index the
dictionary lacks, a read-only object written, a value of the wrong length. Beside those this
module keeps the rules a drive enforces that the library does not:

- a value outside the dictionary's LowLimit / HighLimit is refused (0x06090031 / 0x06090032);
- a PDO's mapping changes only while the PDO is invalid (COB-ID bit 31) and its count is 0,
  in pre-operational; each entry must name an object the dictionary lets be mapped, and the
  PDO can hold 64 bits (0x06040043, 0x08000022, 0x06040041, 0x06040042);
- a mode of operation must be among those 0x6502 names (0x06090030);
- injected faults: writes to one object aborted with a given code, another device type or
  supported modes reported.

The drive's live values (statusword, positions, ...) are read through `live`, a callback the
drive sets, so an SDO read of them gives what a TPDO would. The NMT heartbeat is the drive's
own, on its SYNC clock: canopen's timer thread would make a lockstep run non-deterministic.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import canopen
from canopen import SdoAbortedError, objectdictionary

from rtctl.config.cia402_settings import Cia402FaultsConfig
from rtctl.protocol.cia402_eds import load_dictionary

ABORT_TOO_HIGH = 0x06090031
ABORT_TOO_LOW = 0x06090032
ABORT_INVALID_VALUE = 0x06090030
ABORT_INCOMPATIBLE = 0x06040043
ABORT_STATE = 0x08000022
ABORT_NOT_MAPPABLE = 0x06040041
ABORT_PDO_LENGTH = 0x06040042


class _NoTask:
    """What canopen's NMT slave gets for a periodic heartbeat: nothing runs (the drive sends its
    heartbeat itself, on its SYNC clock)."""

    def stop(self) -> None:
        pass

    def update(self, data: bytes) -> None:
        pass


class DriveDictionary:
    def __init__(
        self,
        path: str | Path,
        node_id: int,
        faults: Cia402FaultsConfig,
        send: Callable[[int, bytes], None],
        rated_torque_mnm: float,
    ) -> None:
        self.od, _ = load_dictionary(path, node_id)
        self.node_id = node_id
        self.faults = faults
        self._send = send
        self.node = canopen.LocalNode(node_id, self.od)
        # Responses and the library's NMT slave reach the bus through this object.
        self.node.sdo.network = self  # type: ignore[assignment]
        self.node.nmt.network = self  # type: ignore[assignment]
        self.node.add_write_callback(self._on_write)
        self.node.add_read_callback(self._on_read)
        self.live: Callable[[int, int], int | None] = lambda index, subindex: None
        # Told of each write the rules let through (the drive acts on some at once: a mode).
        self.written: Callable[[int, int, Any], None] = lambda index, subindex, value: None
        self.operational = False  # set by the drive: mappings change only before it
        self.rated_torque_mnm = (
            float(self.value(0x6076, 0)) if self.has(0x6076) else rated_torque_mnm
        )

    # -- what the library calls ----------------------------------------------------------------
    def send_message(self, can_id: int, data: Any, remote: bool = False) -> None:
        self._send(can_id, bytes(data))

    def send_periodic(self, can_id: int, data: Any, period: float, remote: bool = False) -> _NoTask:
        return _NoTask()

    def on_sdo_request(self, data: bytes | bytearray) -> None:
        self.node.sdo.on_request(0x600 + self.node_id, bytearray(data), 0.0)

    # -- values --------------------------------------------------------------------------------
    def has(self, index: int, subindex: int | None = None) -> bool:
        if index not in self.od:
            return False
        obj = self.od[index]
        if subindex is None or isinstance(obj, objectdictionary.ODVariable):
            return True
        return subindex in obj

    def variable(self, index: int, subindex: int) -> objectdictionary.ODVariable:
        obj = self.od[index]
        if isinstance(obj, objectdictionary.ODVariable):
            return obj
        variable: objectdictionary.ODVariable = obj[subindex]
        return variable

    def value(self, index: int, subindex: int, default: Any = 0) -> Any:
        """The current value of an object (as stored, or the dictionary's), or `default` for
        one the dictionary gives no value (a vendor's EDS often leaves them out)."""
        obj = self.variable(index, subindex)
        try:
            return obj.decode_raw(self.node.get_data(index, subindex))
        except SdoAbortedError:
            return default

    def store(self, index: int, subindex: int, value: Any) -> None:
        """Set a value as the drive itself would (no SDO rules)."""
        obj = self.variable(index, subindex)
        self.node.data_store.setdefault(index, {})[subindex] = obj.encode_raw(value)

    def reset(self, communication_only: bool) -> None:
        """Back to the dictionary's values: the communication area (0x1000–0x1FFF), or all."""
        for index in list(self.node.data_store):
            if not communication_only or 0x1000 <= index <= 0x1FFF:
                del self.node.data_store[index]

    def supported_modes(self) -> int | None:
        """0x6502 as the drive reports it, or None where it has no 0x6502 (any mode goes)."""
        if self.faults.supported_modes is not None:
            return self.faults.supported_modes
        return int(self.value(0x6502, 0)) if self.has(0x6502) else None

    # -- the rules -------------------------------------------------------------------------------
    def _on_read(self, index: int, subindex: int, od: objectdictionary.ODVariable) -> Any:
        if index == 0x1000 and self.faults.device_type is not None:
            return self.faults.device_type
        if index == 0x6502 and self.faults.supported_modes is not None:
            return self.faults.supported_modes
        live = self.live(index, subindex)
        if live is not None:
            return live
        stored = self.node.data_store.get(index, {}).get(subindex)
        if stored is not None or od.value is not None or od.default is not None:
            return None  # the library answers with it
        # A value the dictionary leaves to the device (a vendor's EDS often does): what a
        # device would hold, its identity from the EDS's device information, else zero.
        info = self.od.device_information
        identity = {1: info.vendor_number, 2: info.product_number, 3: info.revision_number}
        if index == 0x1018:
            return identity.get(subindex) or (1 if subindex == 4 else 0)
        return 0 if od.data_type in objectdictionary.NUMBER_TYPES else None

    def _on_write(
        self, index: int, subindex: int, od: objectdictionary.ODVariable, data: bytes
    ) -> None:
        if index == self.faults.sdo_abort_index:
            raise SdoAbortedError(self.faults.sdo_abort_code)
        value: Any = od.decode_raw(data)
        if od.data_type in objectdictionary.NUMBER_TYPES:
            if od.max is not None and value > od.max:
                raise SdoAbortedError(ABORT_TOO_HIGH)
            if od.min is not None and value < od.min:
                raise SdoAbortedError(ABORT_TOO_LOW)
        if 0x1600 <= index <= 0x1603 or 0x1A00 <= index <= 0x1A03:
            self._check_mapping(index, subindex, int(value))
        elif index == 0x6060:
            modes = self.supported_modes()
            if modes is not None and not 0 < int(value) <= 32:
                raise SdoAbortedError(ABORT_INVALID_VALUE)
            if modes is not None and not modes & (1 << (int(value) - 1)):
                raise SdoAbortedError(ABORT_INVALID_VALUE)
        self.written(index, subindex, value)

    def _check_mapping(self, index: int, subindex: int, value: int) -> None:
        if self.operational:
            raise SdoAbortedError(ABORT_STATE)
        communication = index - 0x200  # 0x1600 → 0x1400, 0x1A00 → 0x1800
        if not int(self.value(communication, 1)) & (1 << 31):
            raise SdoAbortedError(ABORT_INCOMPATIBLE)  # the PDO is valid: invalidate it first
        if subindex == 0:
            bits = 0
            for k in range(1, value + 1):
                entry = int(self.value(index, k))
                bits += entry & 0xFF
            if bits > 64:
                raise SdoAbortedError(ABORT_PDO_LENGTH)
            return
        if int(self.value(index, 0)) != 0:
            raise SdoAbortedError(ABORT_INCOMPATIBLE)  # the count must be 0 while entries change
        target, sub, bits = value >> 16, (value >> 8) & 0xFF, value & 0xFF
        if value == 0:
            return
        if not self.has(target, sub):
            raise SdoAbortedError(ABORT_NOT_MAPPABLE)
        obj = self.variable(target, sub)
        if not obj.pdo_mappable or len(obj) != bits:
            raise SdoAbortedError(ABORT_NOT_MAPPABLE)

    # -- the mapping, as the drive reads it -------------------------------------------------
    def pdo(self, communication: int) -> tuple[int, int, tuple[int, ...]] | None:
        """(COB-ID, transmission type, mapping entries) of a valid PDO, or None."""
        if not self.has(communication):
            return None
        cob_id = int(self.value(communication, 1))
        if cob_id & (1 << 31):
            return None
        mapping = communication + 0x200
        count = int(self.value(mapping, 0)) if self.has(mapping) else 0
        entries = tuple(int(self.value(mapping, k)) for k in range(1, count + 1))
        kind = int(self.value(communication, 2)) if self.has(communication, 2) else 255
        return cob_id & 0x7FF, kind, entries


def pack_entries(entries: tuple[int, ...], values: dict[int, int]) -> bytes:
    """A PDO's payload: each entry's value, little-endian in its bits (8, 16 or 32)."""
    out = bytearray()
    for entry in entries:
        bits = entry & 0xFF
        value = values.get(entry >> 8, 0)  # by (index << 8 | subindex)
        size = bits // 8
        out += (value & ((1 << bits) - 1)).to_bytes(size, "little")
    return bytes(out)


def unpack_entries(entries: tuple[int, ...], data: bytes | bytearray) -> dict[int, int] | None:
    """A received PDO's values by (index << 8 | subindex), signed where the object is."""
    sizes = [(e & 0xFF) // 8 for e in entries]
    if len(data) != sum(sizes):
        return None
    out: dict[int, int] = {}
    at = 0
    for entry, size in zip(entries, sizes, strict=True):
        raw = int.from_bytes(data[at : at + size], "little")
        at += size
        out[entry >> 8] = raw
    return out


def signed(value: int, bits: int) -> int:
    return value - (1 << bits) if value >= 1 << (bits - 1) else value
