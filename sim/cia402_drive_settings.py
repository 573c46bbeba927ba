"""The simulated CiA 402 drive's settings, cut from the run's config (sim/device.py), and its
counters of what it saw on the bus."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from rtctl.config.cia402_settings import Cia402FaultsConfig
from rtctl.config.sim_settings import FaultsConfig
from sim.sensing import SimEncoder


@dataclass
class DriveCounters:
    syncs: int = 0
    rpdos: int = 0
    bad_rpdos: int = 0  # wrong length
    sdo_requests: int = 0
    nmt_commands: int = 0
    unknown_frames: int = 0
    unsafe_commands: int = 0  # a non-zero torque while not operation enabled
    emergencies: int = 0
    watchdog_trips: int = 0
    fault_resets: int = 0
    bus_errors: int = 0  # the interface could not deliver a frame (real time only)


@dataclass(frozen=True)
class DriveSimSettings:
    node_id: int
    eds: Path
    period_s: float
    substeps: int
    amplifier_limit: float  # N·m at the load
    gear_ratio: float
    velocity_unit: str
    rated_torque_mnm: float  # where the dictionary has none
    lockstep: bool
    encoder: SimEncoder
    faults: FaultsConfig
    cia402_faults: Cia402FaultsConfig = field(default_factory=Cia402FaultsConfig)
    motor_sign: int = 1
