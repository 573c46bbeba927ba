"""Building the simulated rig device from its settings section: the testbed's amplifier and
encoder, or a CiA 402 drive, as the protocol says; the same plant and encoder either way."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import can

from rtctl.config.hardware import SimulationSettings
from rtctl.core.hal import BackendSinks
from rtctl.core.plant import Plant
from rtctl.core.plant_model import plant_parameters
from rtctl.friction.models import make_friction
from rtctl.protocol.codec import load_protocol
from sim.rig_device import DeviceSettings, SimRigDevice

if TYPE_CHECKING:
    from sim.cia402_drive import SimCia402Drive
from sim.sensing import SimEncoder


def make_plant(settings: SimulationSettings) -> Plant:
    """The true plant with its friction, at the run's initial velocity."""
    plant = Plant(plant_parameters(settings.plant), make_friction(settings.sim.friction))
    plant.reset(settings.initial_velocity)
    return plant


def make_rig_device(
    settings: SimulationSettings,
    bus: can.BusABC,
    now: Callable[[], float],
    sinks: BackendSinks,
) -> SimRigDevice | SimCia402Drive:
    """The simulated rig speaking the protocol the settings name (the CiA 402 drive's
    modules, and canopen with them, imported only for it)."""
    if settings.driver.protocol == "cia402":
        return make_cia402_drive(settings, bus, now, sinks)
    sim = settings.sim
    device = DeviceSettings(
        period_s=settings.period_s,
        substeps=sim.substeps,
        amplifier_limit=sim.amplifier.limit,
        command_timeout_s=sim.amplifier.command_timeout_s,
        counts_per_rev=sim.encoder.counts_per_rev or settings.driver.counts_per_rev,
        velocity_mode=sim.encoder.velocity,
        tracking_bandwidth_hz=sim.encoder.tracking_bandwidth_hz,
        latency_s=sim.encoder.latency_s,
        lockstep=settings.lockstep,
        faults=sim.faults,
        encoder_sign=sim.wiring.encoder_sign,
        motor_sign=sim.wiring.motor_sign,
        command_step=sim.amplifier.command_step,
        apply_at_sync=sim.amplifier.apply_at_sync,
    )
    return SimRigDevice(bus, load_protocol(), make_plant(settings), device, now, sinks.plant)


def make_encoder(settings: SimulationSettings) -> SimEncoder:
    sim = settings.sim
    return SimEncoder(
        sim.encoder.counts_per_rev or settings.driver.counts_per_rev,
        sim.encoder.velocity,
        sim.encoder.tracking_bandwidth_hz,
        sim.encoder.latency_s,
        settings.period_s,
        sim.wiring.encoder_sign,
    )


def make_cia402_drive(
    settings: SimulationSettings, bus: can.BusABC, now: Callable[[], float], sinks: BackendSinks
) -> SimCia402Drive:
    from rtctl.protocol.cia402_eds import default_eds, load_dictionary
    from sim.cia402_drive import SimCia402Drive
    from sim.cia402_drive_settings import DriveSimSettings

    sim, cia402 = settings.sim, settings.driver.cia402
    eds = sim.cia402.eds or cia402.eds
    _, node_id = load_dictionary(eds, sim.cia402.node_id or cia402.node_id)
    drive = DriveSimSettings(
        node_id=node_id,
        eds=Path(eds) if eds else default_eds(),
        period_s=settings.period_s,
        substeps=sim.substeps,
        amplifier_limit=sim.amplifier.limit,
        gear_ratio=cia402.gear_ratio,
        velocity_unit=cia402.velocity_unit,
        rated_torque_mnm=sim.cia402.rated_torque_mnm,
        lockstep=settings.lockstep,
        encoder=make_encoder(settings),
        faults=sim.faults,
        cia402_faults=sim.cia402.faults,
        motor_sign=sim.wiring.motor_sign,
    )
    return SimCia402Drive(bus, make_plant(settings), drive, now, sinks.plant)
