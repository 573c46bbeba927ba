"""The simulated CiA 402 drive's PDOs as the master mapped them: each TPDO packed from the
drive's process values, the RPDO unpacked into controlword and target torque, by one struct
each for the objects rtctl maps (any other mapping through the dictionary's generic entries)."""

from __future__ import annotations

import struct
from typing import Final

import can

from sim.cia402_dictionary import pack_entries, signed, unpack_entries

# The process values a TPDO can carry or an SDO read, by (index << 8 | subindex), to their place
# in SimCia402Drive._values; and the struct code of each object a PDO of rtctl's maps (the RPDO's
# too: one missing sends every RPDO down the generic path, a struct call per entry).
LIVE: Final = {0x604100: 0, 0x606400: 1, 0x607700: 2, 0x606C00: 3, 0x603F00: 4, 0x606100: 5}
_CODES: Final = {
    0x604000: "H",
    0x607100: "h",
    0x604100: "H",
    0x606400: "i",
    0x607700: "h",
    0x606C00: "i",
    0x603F00: "H",
    0x606100: "b",
}


class Tpdo:
    """A TPDO as mapped: its entries packed from the drive's process values by one struct."""

    def __init__(self, cob_id: int, kind: int, entries: tuple[int, ...]) -> None:
        self.cob_id = cob_id
        self.kind = kind
        keys = [entry >> 8 for entry in entries]
        self.known = all(key in LIVE for key in keys)
        self.at = tuple(LIVE.get(key, 0) for key in keys)
        self.entries = entries
        self._struct = struct.Struct("<" + "".join(_CODES.get(key, "x") for key in keys))
        # Built once and refilled (the wire hands each receiver its own copy).
        self.frame = can.Message(arbitration_id=cob_id, data=bytearray(), is_extended_id=False)

    def pack(self, values: tuple[int, ...]) -> bytes:
        if not self.known:  # an object the drive keeps no live value of: its stored value
            return pack_entries(self.entries, {k: values[i] for k, i in LIVE.items()})
        data: bytes = self._struct.pack(*[values[i] for i in self.at])
        return data


class Rpdo:
    """The RPDO as mapped: (controlword, target torque) out of it, -1 / 0 where not mapped."""

    def __init__(self, cob_id: int, entries: tuple[int, ...]) -> None:
        self.cob_id = cob_id
        self.entries = entries
        keys = [entry >> 8 for entry in entries]
        self.known = all(key in _CODES for key in keys) and len(keys) == 2
        self.at_cw = keys.index(0x604000) if 0x604000 in keys else -1
        self.at_torque = keys.index(0x607100) if 0x607100 in keys else -1
        self._struct = struct.Struct("<" + "".join(_CODES.get(key, "x") for key in keys))

    def unpack(self, data: bytes) -> tuple[int, int] | None:
        if self.known and self.at_cw >= 0 and self.at_torque >= 0:
            if len(data) != self._struct.size:
                return None
            values = self._struct.unpack(data)
            return values[self.at_cw], values[self.at_torque]
        by_key = unpack_entries(self.entries, data)
        if by_key is None:
            return None
        return by_key.get(0x604000, -1), signed(by_key.get(0x607100, 0), 16)
