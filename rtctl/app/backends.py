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
from dataclasses import dataclass
from typing import Any

from rtctl.config import CanConfig, RunConfig
from rtctl.config.hardware import DriverSettings, SimulationSettings
from rtctl.core.hal import Backend, BackendFactory, BackendSinks
from rtctl.errors import HardwareError
from rtctl.protocol.bus import open_bus


def simulated_bus(can_config: CanConfig, lockstep: bool, wire: str) -> CanConfig:
    """The bus the driver and the simulated rig share: python-can's `virtual` interface is
    swapped for the lockstep wire when the run is in lockstep and `sim.wire` is auto."""
    if can_config.interface == "virtual" and lockstep and wire == "auto":
        return dataclasses.replace(can_config, interface="lockstep")
    return can_config


def open_sim_backend(
    settings: SimulationSettings, now: Callable[[], float], sinks: BackendSinks
) -> Backend:
    from drivers.backend import make_driver
    from sim.device import make_rig_device

    lockstep = settings.lockstep
    can_config = simulated_bus(settings.driver.can, lockstep, settings.sim.wire)
    device_bus = open_bus(can_config)
    try:
        driver_bus = open_bus(can_config)
    except Exception:
        device_bus.shutdown()
        raise
    device = make_rig_device(settings, device_bus, now, sinks)
    driver_settings = dataclasses.replace(settings.driver, can=can_config)
    driver = make_driver(
        driver_settings, driver_bus, now, sinks, pump=device.service if lockstep else None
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


@dataclass(frozen=True)
class SimulatedRig:
    """The simulated rig alone on a bus other processes share (`rtctl sim-rig`): the device
    (either protocol's) and how to leave the bus."""

    device: Any
    close: Callable[[], None]


def open_simulated_rig(
    settings: SimulationSettings, now: Callable[[], float], sinks: BackendSinks
) -> SimulatedRig:
    """The rig device on the configured bus, in real time, with no driver beside it: the
    controller is another process (`rtctl run` with `backend: can`)."""
    from sim.device import make_rig_device

    bus = open_bus(settings.driver.can)
    try:
        device = make_rig_device(settings, bus, now, sinks)
    except Exception:
        bus.shutdown()
        raise
    return SimulatedRig(device, bus.shutdown)


@dataclass(frozen=True)
class BackendEntry:
    """A backend by name: how its settings section is cut from a run's config, and its
    factory, imported when the backend is chosen (not when rtctl is imported)."""

    section: Callable[[RunConfig, float], Any]  # (config, the plant's initial velocity)
    factory: Callable[[], BackendFactory[Any]]


def _can() -> BackendFactory[DriverSettings]:
    from drivers.backend import open_can_backend

    return open_can_backend


def _direct() -> BackendFactory[SimulationSettings]:
    from sim.direct import open_direct_backend

    return open_direct_backend


def _sim() -> BackendFactory[SimulationSettings]:
    return open_sim_backend


BACKENDS: dict[str, BackendEntry] = {
    "sim": BackendEntry(SimulationSettings.of, _sim),
    # a real rig has no plant to start: its section is the driver's alone
    "can": BackendEntry(lambda config, initial_velocity: DriverSettings.of(config), _can),
    "direct": BackendEntry(SimulationSettings.of, _direct),
}


def open_backend(
    config: RunConfig,
    now: Callable[[], float],
    sinks: BackendSinks,
    initial_velocity: float = 0.0,
) -> Backend:
    """The backend `config.backend` names, opened on its own section of `config`."""
    try:
        entry = BACKENDS[config.backend]
    except KeyError:
        known = ", ".join(BACKENDS)
        raise HardwareError(f"no backend named {config.backend!r}; known: {known}") from None
    return entry.factory()(entry.section(config, initial_velocity), now, sinks)
