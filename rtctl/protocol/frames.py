"""The frames a run's protocol puts on the bus, by id: their names and payload lengths, recorded
with each run (MCAP metadata `can_frames`, `can_frame_names`) so an analysis or an export names
and counts them without the DBC or the drive's dictionary at hand."""

from __future__ import annotations

from dataclasses import dataclass

from rtctl.config import RunConfig
from rtctl.config.cia402_settings import Cia402Config
from rtctl.protocol import cia402 as co
from rtctl.protocol.busload import pdo_bytes
from rtctl.protocol.cia402_eds import load_dictionary
from rtctl.protocol.codec import load_protocol


@dataclass(frozen=True)
class NamedFrame:
    name: str
    length: int  # payload bytes (the longest, for a service of several)


def cia402_frames(cfg: Cia402Config) -> dict[int, NamedFrame]:
    """The CANopen frames of a CiA 402 run: NMT, SYNC, the drive's EMCY, SDO both ways and
    heartbeat, the controller's heartbeat, and the PDOs as configured."""
    _, node = load_dictionary(cfg.eds, cfg.node_id)
    frames = {
        co.NMT_ID: NamedFrame("NMT", 2),
        co.SYNC_ID: NamedFrame("SYNC", 0),
        co.EMCY_BASE + node: NamedFrame("EMCY", 8),
        co.SDO_TX_BASE + node: NamedFrame("SDO answer", 8),
        co.SDO_RX_BASE + node: NamedFrame("SDO request", 8),
        co.HEARTBEAT_BASE + node: NamedFrame("drive heartbeat", 1),
        co.HEARTBEAT_BASE + cfg.controller_node_id: NamedFrame("controller heartbeat", 1),
        co.RPDO_BASE[0] + node: NamedFrame(f"RPDO1 ({', '.join(cfg.rpdo)})", pdo_bytes(cfg.rpdo)),
    }
    for k, names in enumerate(cfg.tpdos):
        frames[co.TPDO_BASE[k] + node] = NamedFrame(
            f"TPDO{k + 1} ({', '.join(names)})", pdo_bytes(names)
        )
    return frames


def frames_of(config: RunConfig) -> dict[int, NamedFrame]:
    """The run's protocol's frames: the DBC's for the testbed protocol, CANopen's for cia402."""
    if config.protocol == "cia402":
        return cia402_frames(config.cia402)
    return {f.frame_id: NamedFrame(f.name, f.length) for f in load_protocol().frames.values()}
