"""The `sim` backend: the very driver the rig uses, on a bus where a simulated rig answers.

Lockstep: the device runs in the driver's thread and answers each SYNC synchronously (the
driver's pump), so a run is deterministic and as fast as the CPU allows. Real time: the device
runs in its own thread, blocking on the bus, and advances its plant by the elapsed monotonic
time between SYNCs.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

from drivers.bus import open_bus
from drivers.can_servo import CanServoDriver
from rtctl.config import RunConfig
from rtctl.friction import make_friction
from rtctl.hal import Backend, FrameSink, RowSink
from rtctl.protocol import load_protocol
from sim.plant import Plant, plant_parameters
from sim.rig_device import DeviceSettings, SimRigDevice


def open_sim_backend(
    config: RunConfig,
    now: Callable[[], float],
    frame_sink: FrameSink | None,
    plant_sink: RowSink | None,
    initial_velocity: float,
) -> Backend:
    protocol = load_protocol()
    lockstep = config.clock == "lockstep"
    plant = Plant(plant_parameters(config.sim.plant), make_friction(config.sim.friction))
    plant.reset(initial_velocity)
    device_bus = open_bus(config.can)
    try:
        driver_bus = open_bus(config.can)
    except Exception:
        device_bus.shutdown()
        raise
    settings = DeviceSettings(
        period_s=config.period_s,
        substeps=config.sim.substeps,
        amplifier_limit=config.sim.amplifier.limit,
        counts_per_rev=config.encoder.counts_per_rev,
        velocity_mode=config.sim.encoder.velocity,
        lockstep=lockstep,
    )
    device = SimRigDevice(device_bus, protocol, plant, settings, now, plant_sink)
    driver = CanServoDriver(
        driver_bus,
        protocol,
        counts_per_rev=config.encoder.counts_per_rev,
        velocity_source=config.encoder.velocity_source,
        period_s=config.period_s,
        feedback_timeout_s=config.can.feedback_timeout_s,
        now=now,
        frame_sink=frame_sink,
        pump=device.service if lockstep else None,
    )
    stop = threading.Event()
    thread: threading.Thread | None = None
    if not lockstep:
        thread = threading.Thread(
            target=device.serve_forever, args=(stop,), name="sim-rig-device", daemon=True
        )
        thread.start()

    def close() -> None:
        try:
            driver.shutdown()
            if lockstep:
                device.service()  # let the device see the disabling command
            else:
                time.sleep(0.01)
        finally:
            stop.set()
            if thread is not None:
                thread.join(timeout=1.0)
            driver_bus.shutdown()
            device_bus.shutdown()

    return Backend(hardware=driver, close=close, extras={"device": device, "plant": plant})
