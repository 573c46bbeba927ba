"""CRC-8/SAE-J1850 (poly 0x1D, init 0xFF, xorout 0xFF), the CRC of AUTOSAR E2E profile 1.

Eight lines with a table, rather than a dependency, because the hot path checks a CRC on
three frames a cycle and a table lookup per byte is the fastest thing Python can do here.
"""

from __future__ import annotations


def _table() -> tuple[int, ...]:
    rows = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        rows.append(crc)
    return tuple(rows)


TABLE = _table()


def crc8_j1850(data: bytes | bytearray | memoryview, start: int = 0xFF) -> int:
    crc = start
    table = TABLE
    for b in data:
        crc = table[crc ^ b]
    return crc ^ 0xFF
