"""Building the simulated rig device from a run's config."""

from __future__ import annotations

from collections.abc import Callable

import can

from rtctl.config import RunConfig
from rtctl.core.hal import RowSink
from rtctl.core.plant import Plant
from rtctl.core.plant_model import plant_parameters
from rtctl.friction.models import make_friction
from rtctl.protocol.codec import load_protocol
from sim.rig_device import DeviceSettings, SimRigDevice


def make_rig_device(
    config: RunConfig,
    bus: can.BusABC,
    now: Callable[[], float],
    plant_sink: RowSink | None,
    initial_velocity: float,
) -> SimRigDevice:
    plant = Plant(plant_parameters(config.simulated_plant), make_friction(config.sim.friction))
    plant.reset(initial_velocity)
    settings = DeviceSettings(
        period_s=config.period_s,
        substeps=config.sim.substeps,
        amplifier_limit=config.sim.amplifier.limit,
        command_timeout_s=config.sim.amplifier.command_timeout_s,
        counts_per_rev=config.sim.encoder.counts_per_rev or config.encoder.counts_per_rev,
        velocity_mode=config.sim.encoder.velocity,
        tracking_bandwidth_hz=config.sim.encoder.tracking_bandwidth_hz,
        latency_s=config.sim.encoder.latency_s,
        lockstep=config.clock == "lockstep",
        faults=config.sim.faults,
        encoder_sign=config.sim.wiring.encoder_sign,
        motor_sign=config.sim.wiring.motor_sign,
    )
    return SimRigDevice(bus, load_protocol(), plant, settings, now, plant_sink)
