"""The `sim` backend: the very driver the rig uses, on a bus where a simulated rig answers.

It lives in rtctl because it is the one place that joins the two sides: drivers/ and sim/ never
import each other, and rtctl imports both only here, on demand, when this backend is chosen.

Lockstep: the device runs in the driver's thread and answers each SYNC synchronously (the
driver's pump), so a run is deterministic and as fast as the CPU allows. Real time: the device
runs in its own thread, blocking on the bus, and advances its plant by the elapsed monotonic
time between SYNCs.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections.abc import Callable

from rtctl.canbus import open_bus
from rtctl.config import CanConfig, RunConfig
from rtctl.hal import Backend, FrameSink, RowSink


def simulated_bus(config: RunConfig) -> CanConfig:
    """The bus the driver and the simulated rig share: python-can's `virtual` interface is
    swapped for the lockstep wire when the run is in lockstep and `sim.wire` is auto."""
    if (
        config.can.interface == "virtual"
        and config.clock == "lockstep"
        and config.sim.wire == "auto"
    ):
        return dataclasses.replace(config.can, interface="lockstep")
    return config.can


def open_sim_backend(
    config: RunConfig,
    now: Callable[[], float],
    frame_sink: FrameSink | None,
    plant_sink: RowSink | None,
    initial_velocity: float,
) -> Backend:
    from drivers.backend import make_driver
    from sim.device import make_rig_device

    lockstep = config.clock == "lockstep"
    can_config = simulated_bus(config)
    device_bus = open_bus(can_config)
    try:
        driver_bus = open_bus(can_config)
    except Exception:
        device_bus.shutdown()
        raise
    device = make_rig_device(config, device_bus, now, plant_sink, initial_velocity)
    driver = make_driver(
        config, driver_bus, now, frame_sink, pump=device.service if lockstep else None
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

    return Backend(
        hardware=driver,
        close=close,
        extras={"device": device, "plant": device.plant},
        threads=(thread,) if thread is not None else (),
    )
