"""CRC-8/SAE-J1850 (poly 0x1D, init 0xFF, xorout 0xFF), the CRC of AUTOSAR E2E profile 1.

Written here rather than taken from a dependency because the hot path checks a CRC on six
frames a cycle and wants it from an integer, not from bytes: see `chunk_tables`.
"""

from __future__ import annotations

import functools


def _table() -> tuple[int, ...]:
    rows = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        rows.append(crc)
    return tuple(rows)


TABLE = _table()


def register(start: int, data: bytes | bytearray | memoryview) -> int:
    """The CRC register after `data`, from `start`, before the final xor."""
    crc = start
    for b in data:
        crc = TABLE[crc ^ b]
    return crc


def crc8_j1850(data: bytes | bytearray | memoryview, start: int = 0xFF) -> int:
    return register(start, data) ^ 0xFF


def register_after_zeros(start: int, nbytes: int) -> int:
    return register(start, bytes(nbytes))


@functools.lru_cache(maxsize=4)
def chunk_tables(nbytes: int) -> tuple[bytes, ...]:
    """Tables that give the CRC of `nbytes` bytes, read as a little-endian integer `w`, in
    one lookup per two bytes: register(start, data) = register(start, zeros) ^ T0[w & 0xFFFF]
    ^ T1[(w >> 16) & 0xFFFF] ^ ... The CRC register update is linear over GF(2) in the
    register and the data, so each byte's share can be tabled by its position and the shares
    xor-ed; pairing positions halves the lookups. A pack or unpack then needs no bytes loop,
    no slice and no call."""
    singles = []
    for position in range(nbytes):
        tail = bytes(nbytes - position - 1)
        singles.append([register(0, bytes((b,)) + tail) for b in range(256)])
    tables = []
    for position in range(0, nbytes, 2):
        low = singles[position]
        if position + 1 < nbytes:
            high = singles[position + 1]
            tables.append(bytes([low[x & 0xFF] ^ high[x >> 8] for x in range(65536)]))
        else:
            tables.append(bytes(low))
    return tuple(tables)
