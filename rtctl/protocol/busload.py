"""CAN bus load of a protocol's cycle at a loop rate (classic CAN, 11-bit ids): the frames
sent every cycle, and the periodic ones (heartbeats) at their own periods."""

from __future__ import annotations

from dataclasses import dataclass

from rtctl.config import RunConfig
from rtctl.config.cia402_settings import Cia402Config
from rtctl.protocol.cia402 import OBJECTS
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
class Frame:
    name: str
    payload: int  # bytes


@dataclass(frozen=True)
class Periodic:
    frame: Frame
    period_s: float


@dataclass(frozen=True)
class Traffic:
    """What a protocol puts on the bus: `cycle` every control period, `periodic` each at its
    own period whatever the rate."""

    protocol: str
    cycle: tuple[Frame, ...]
    periodic: tuple[Periodic, ...]

    def cycle_bits(self, worst_case: bool) -> int:
        return sum(frame_bits(f.payload, worst_case) for f in self.cycle)

    def periodic_bits_per_s(self, worst_case: bool) -> float:
        return sum(frame_bits(p.frame.payload, worst_case) / p.period_s for p in self.periodic)


@dataclass(frozen=True)
class BusLoad:
    nominal: float  # share of the bitrate without stuffing
    worst_case: float  # share with worst-case stuffing
    max_rate_hz: float  # highest loop rate whose worst case fits the bus

    def max_rate_within(self, share: float, traffic: Traffic, bitrate: int) -> float:
        """The highest loop rate whose worst case is at most `share` of the bitrate."""
        room = share * bitrate - traffic.periodic_bits_per_s(True)
        return max(0.0, room / traffic.cycle_bits(True))


def testbed_traffic(protocol: TestbedProtocol | None = None) -> Traffic:
    """The testbed protocol's frames, from the DBC: SYNC, feedback, status and command a cycle,
    both heartbeats at the DBC's period."""
    p = protocol or load_protocol()
    period = p.heartbeat_period_s
    return Traffic(
        "testbed",
        tuple(Frame(f.name, f.length) for f in p.cycle_frames),
        tuple(Periodic(Frame(f.name, f.length), period) for f in p.heartbeats),
    )


def bus_load(rate_hz: float, bitrate: int, traffic: Traffic | None = None) -> BusLoad:
    t = traffic or testbed_traffic()

    def share(worst: bool) -> float:
        return (rate_hz * t.cycle_bits(worst) + t.periodic_bits_per_s(worst)) / bitrate

    return BusLoad(
        nominal=share(False),
        worst_case=share(True),
        max_rate_hz=(bitrate - t.periodic_bits_per_s(True)) / t.cycle_bits(True),
    )


def arithmetic(rate_hz: float, bitrate: int, traffic: Traffic) -> str:
    """The worst case in words: each frame's bits, the sum, the rate, the share."""
    cycle = " + ".join(f"{f.name} {f.payload} B" for f in traffic.cycle)
    beats = " + ".join(f"{p.frame.name} every {p.period_s * 1e3:g} ms" for p in traffic.periodic)
    load = bus_load(rate_hz, bitrate, traffic)
    return (
        f"{traffic.protocol} cycle {cycle} = {traffic.cycle_bits(True)} bits worst case "
        f"× {rate_hz:g} Hz, plus {beats} ({traffic.periodic_bits_per_s(True):.0f} bit/s) = "
        f"{100 * load.worst_case:.1f} % of {bitrate} bit/s"
    )


def cia402_traffic(cfg: Cia402Config) -> Traffic:
    """The CiA 402 cycle as configured: SYNC (no payload), the RPDO, each TPDO; the drive's
    heartbeat and the controller's at their periods (1 byte each). The PDOs' sizes are the
    mapped objects'; bring-up may map fewer where a dictionary lacks optional ones."""
    rpdo = Frame("RPDO1", pdo_bytes(cfg.rpdo))
    tpdos = tuple(Frame(f"TPDO{k}", pdo_bytes(names)) for k, names in enumerate(cfg.tpdos, 1))
    beats = (
        Periodic(Frame("drive heartbeat", 1), cfg.heartbeat_producer_ms / 1e3),
        Periodic(Frame("controller heartbeat", 1), cfg.controller_heartbeat_ms / 1e3),
    )
    return Traffic("cia402", (Frame("SYNC", 0), rpdo, *tpdos), beats)


def pdo_bytes(names: tuple[str, ...]) -> int:
    """A PDO's payload: its objects' bits, in whole bytes."""
    return (sum(OBJECTS[name].bits for name in names) + 7) // 8


def traffic_of(config: RunConfig) -> Traffic:
    """The traffic of the run's protocol."""
    return cia402_traffic(config.cia402) if config.protocol == "cia402" else testbed_traffic()
