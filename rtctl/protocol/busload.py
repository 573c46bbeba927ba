"""CAN bus load of the protocol at a loop rate, from the DBC's frame sizes and heartbeat
period (classic CAN, 11-bit ids)."""

from __future__ import annotations

from dataclasses import dataclass

from rtctl.protocol.codec import TestbedProtocol, load_protocol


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


def bus_load(rate_hz: float, bitrate: int, protocol: TestbedProtocol | None = None) -> BusLoad:
    p = protocol or load_protocol()
    # Every cycle's frames at the loop rate; each heartbeat at its own period, whatever the rate.
    cycle_payloads = [f.length for f in p.cycle_frames]
    beat_payloads = [f.length for f in p.heartbeats]
    beat_hz = 1.0 / p.heartbeat_period_s

    def bits_per_s(rate: float, worst: bool) -> float:
        cycle = sum(frame_bits(n, worst) for n in cycle_payloads)
        beats = sum(frame_bits(n, worst) for n in beat_payloads)
        return rate * cycle + beat_hz * beats

    cycle_worst = sum(frame_bits(n, True) for n in cycle_payloads)
    beats_worst = beat_hz * sum(frame_bits(n, True) for n in beat_payloads)
    return BusLoad(
        nominal=bits_per_s(rate_hz, False) / bitrate,
        worst_case=bits_per_s(rate_hz, True) / bitrate,
        max_rate_hz=(bitrate - beats_worst) / cycle_worst,
    )
