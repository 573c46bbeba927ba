"""Building the simulated rig device from a run's config."""

from __future__ import annotations

from collections.abc import Callable

import can

from rtctl.config.hardware import SimulationSettings
from rtctl.core.hal import BackendSinks
from rtctl.core.plant import Plant
from rtctl.core.plant_model import plant_parameters
from rtctl.friction.models import make_friction
from rtctl.protocol.codec import load_protocol
from sim.rig_device import DeviceSettings, SimRigDevice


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
) -> SimRigDevice:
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
    )
    return SimRigDevice(bus, load_protocol(), make_plant(settings), device, now, sinks.plant)
