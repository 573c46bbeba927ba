"""Settings of the CiA 402 protocol (`protocol: cia402`): the drive as the controller reaches
it (`cia402:`), and the simulated CiA 402 drive (`sim.cia402:`) with the faults it injects.

Units at the boundary: the controller's command is a torque at the load in N·m; the drive
takes it in per mille of its rated torque (0x6076, mN·m, at the motor) through the gear
(`gear_ratio` motor turns per load turn); position comes in the drive's increments, counted
as `encoder.counts_per_rev` a load revolution; velocity in the drive's unit (`velocity_unit`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from rtctl.config.schema import setting
from rtctl.errors import ConfigError

PdoName = Literal[
    "controlword", "target_torque", "statusword", "position", "torque", "velocity", "error_code"
]
SENT = ("controlword", "target_torque")  # the RPDO's objects
RECEIVED = ("statusword", "position", "torque", "velocity", "error_code")  # the TPDOs'
REQUIRED = ("statusword", "position")  # the rest are read where mapped


@dataclass(frozen=True)
class Cia402Config:
    # The drive's node id (1-127); null: the DCF's ([DeviceComissioning] NodeID), so an EDS
    # needs one here.
    node_id: int | None = setting(1, ge=1, le=127)
    # The drive's EDS or DCF; null: rtctl's own (config/cia402/rtctl-sim-drive.eds), the
    # standard objects only.
    eds: str | None = None
    mode: Literal["cst"] = "cst"  # cyclic synchronous torque: the controller computes a torque
    heartbeat_producer_ms: int = setting(100, ge=1, le=65535, unit="ms")  # the drive's (0x1017)
    # The drive watches the controller's heartbeat and faults when it is this late (0x1016);
    # 0: not asked for.
    heartbeat_consumer_ms: int = setting(100, ge=0, le=65535, unit="ms")
    controller_node_id: int = setting(127, ge=1, le=127)  # the controller's own heartbeat id
    controller_heartbeat_ms: int = setting(20, ge=1, le=10000, unit="ms")
    sdo_timeout_s: float = setting(0.3, gt=0.0, le=10.0, unit="s")
    bootup_timeout_s: float = setting(1.0, gt=0.0, le=60.0, unit="s")
    # The motor's rated torque, which the per mille counts from: null: the drive's (0x6076);
    # a value: written to 0x6076 where writable (a read-only one must agree), and needed where
    # the drive has no 0x6076.
    rated_torque_mnm: float | None = setting(None, gt=0.0, unit="mN·m")
    gear_ratio: float = setting(1.0, gt=0.0)  # motor turns per load turn
    velocity_unit: Literal["increments/s", "rpm"] = "increments/s"  # 0x606C (rpm: the motor's)
    # The PDO layout (where the default does not fit the drive): the RPDO's objects, and each
    # TPDO's, in order; each PDO 64 bits at most.
    rpdo: tuple[PdoName, ...] = ("controlword", "target_torque")
    tpdos: tuple[tuple[PdoName, ...], ...] = (
        ("statusword", "position", "torque"),
        ("velocity", "error_code"),
    )

    def validate(self, path: str) -> None:
        """The layout's own rules; how many bits a PDO takes is the protocol's to say
        (rtctl.app.preflight checks it before anything moves)."""
        consumer, beat = self.heartbeat_consumer_ms, self.controller_heartbeat_ms
        if consumer and consumer <= beat:
            raise ConfigError(
                f"{path}.heartbeat_consumer_ms",
                f"more than controller_heartbeat_ms ({beat} ms), or 0",
                consumer,
            )
        if sorted(self.rpdo) != sorted(SENT):
            raise ConfigError(f"{path}.rpdo", f"{' and '.join(SENT)}, each once", list(self.rpdo))
        mapped = [name for tpdo in self.tpdos for name in tpdo]
        if not 1 <= len(self.tpdos) <= 4 or any(not tpdo for tpdo in self.tpdos):
            raise ConfigError(f"{path}.tpdos", "one to four TPDOs, none empty", mapped)
        twice = sorted({n for n in mapped if mapped.count(n) > 1})
        strays = [n for n in mapped if n not in RECEIVED]
        missing = [n for n in REQUIRED if n not in mapped]
        if twice or strays or missing:
            raise ConfigError(
                f"{path}.tpdos",
                f"objects of {', '.join(RECEIVED)}, each once, {' and '.join(REQUIRED)} among them",
                mapped,
            )


@dataclass(frozen=True)
class Cia402FaultsConfig:
    """Faults the simulated CiA 402 drive injects, each off by default; beside them the bus
    faults of `sim.faults` act on its TPDOs (a corrupted frame is one CAN discards: dropped)."""

    emcy_at_s: float | None = None  # an EMCY (emcy_code) and the fault it reports, from then
    emcy_code: int = setting(0x2310, ge=1, le=0xFFFF)  # 0x2310 over current
    following_error_at_s: float | None = None  # statusword bit 13 and EMCY 0x8611, from then
    # A fault in the statusword and 0x603F (statusword_fault_code) and no EMCY, as a drive
    # whose EMCY is switched off reports it, from then.
    statusword_fault_at_s: float | None = None
    statusword_fault_code: int = setting(0x5441, ge=1, le=0xFFFF)  # 0x5441: enable input
    internal_limit_at_s: float | None = None  # statusword bit 11 (a warning), from then
    heartbeat_stops_at_s: float | None = None  # the drive's heartbeat stops from then
    bootup_at_s: float | None = None  # the drive resets itself then (boot-up mid-run)
    sdo_abort_index: int | None = setting(None, ge=0, le=0xFFFF)  # writes to it aborted
    sdo_abort_code: int = setting(0x06040041, ge=1, le=0xFFFFFFFF)  # object cannot be mapped
    never_answers: bool = False  # the node sends nothing at all
    device_type: int | None = setting(None, ge=0, le=0xFFFFFFFF)  # 0x1000 in place of the EDS's
    supported_modes: int | None = setting(None, ge=0, le=0xFFFFFFFF)  # 0x6502 likewise
    no_heartbeat_consumer: bool = False  # the drive ignores 0x1016 (its watchdog is broken)


@dataclass(frozen=True)
class SimCia402Config:
    # The simulated drive's dictionary; null: cia402.eds, or rtctl's own where that is null.
    eds: str | None = None
    node_id: int | None = setting(None, ge=1, le=127)  # null: cia402.node_id (or the DCF's)
    # The drive's rated torque where its dictionary has no 0x6076 (else 0x6076's default).
    rated_torque_mnm: float = setting(1000.0, gt=0.0, unit="mN·m")
    faults: Cia402FaultsConfig = setting(Cia402FaultsConfig())
