"""The composition root: the backends a run can drive, by name, and the one module of rtctl that
names drivers/ and sim/. It imports them on demand, when a backend is chosen (python-can's
interface registry does the same), so the rest of rtctl never knows which backend runs, and
drivers/ and sim/ never import each other.

- `can`: the driver on a real bus (the rig), nothing simulated.
- `sim`: the very driver the rig uses, on a bus where a simulated rig device answers.
- `direct`: the loop against the plant with no bus at all, the benchmarks' floor.

The `sim` backend, in lockstep: the device runs in the driver's thread and answers each SYNC
synchronously (the driver's pump), so a run is deterministic and as fast as the CPU allows. In
real time the device runs in its own thread, blocking on the bus, and advances its plant by the
elapsed monotonic time between SYNCs.

"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections.abc import Callable

from rtctl.config import CanConfig, RunConfig
from rtctl.core.hal import Backend, BackendFactory, FrameSink, RowSink
from rtctl.errors import HardwareError
from rtctl.protocol.bus import open_bus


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
        true_velocity=lambda: device.plant.velocity,
    )


# Each backend's factory, imported when the backend is chosen (not when rtctl is imported).
def _can() -> BackendFactory:
    from drivers.backend import open_can_backend

    return open_can_backend


def _direct() -> BackendFactory:
    from sim.direct import open_direct_backend

    return open_direct_backend


def _sim() -> BackendFactory:
    return open_sim_backend


BACKENDS: dict[str, Callable[[], BackendFactory]] = {"sim": _sim, "can": _can, "direct": _direct}


def backend_factory(name: str) -> BackendFactory:
    try:
        load = BACKENDS[name]
    except KeyError:
        raise HardwareError(f"no backend named {name!r}; known: {', '.join(BACKENDS)}") from None
    return load()
