"""CAN bus load of the protocol at a loop rate, from frame sizes (classic CAN, 11-bit ids)."""

from __future__ import annotations

from dataclasses import dataclass

# Frames per control cycle: SYNC (1 byte), encoder feedback, amplifier status, command (8 each).
CYCLE_PAYLOADS = (1, 8, 8, 8)
# Heartbeats: two 2-byte frames (controller and device) at this rate, whatever the loop rate.
HEARTBEAT_HZ = 10.0
HEARTBEAT_PAYLOADS = (2, 2)


def frame_bits(payload: int, worst_case: bool) -> int:
    """Bits on the wire for a classic base frame, with or without worst-case bit stuffing.

    47 bits of overhead (SOF, id, control, CRC, ACK, EOF, intermission) plus the payload; at
    worst one stuff bit per four bits of the 34 + 8n stuffable bits.
    """
    bits = 47 + 8 * payload
    if worst_case:
        bits += (34 + 8 * payload - 1) // 4
    return bits


@dataclass(frozen=True)
class BusLoad:
    nominal: float  # share of the bitrate without stuffing
    worst_case: float  # share with worst-case stuffing
    max_rate_hz: float  # highest loop rate whose worst case fits the bus


def bus_load(rate_hz: float, bitrate: int) -> BusLoad:
    def bits_per_s(rate: float, worst: bool) -> float:
        cycle = sum(frame_bits(n, worst) for n in CYCLE_PAYLOADS)
        beats = sum(frame_bits(n, worst) for n in HEARTBEAT_PAYLOADS)
        return rate * cycle + HEARTBEAT_HZ * beats

    cycle_worst = sum(frame_bits(n, True) for n in CYCLE_PAYLOADS)
    beats_worst = HEARTBEAT_HZ * sum(frame_bits(n, True) for n in HEARTBEAT_PAYLOADS)
    return BusLoad(
        nominal=bits_per_s(rate_hz, False) / bitrate,
        worst_case=bits_per_s(rate_hz, True) / bitrate,
        max_rate_hz=(bitrate - beats_worst) / cycle_worst,
    )
