"""The `can` backend: the driver on a real bus (the rig), nothing simulated; and the one place
that builds the driver from its settings section (the testbed's or the CiA 402 one, as the
protocol says), for this backend and the simulated one."""

from __future__ import annotations

import time
from collections.abc import Callable

import can

from drivers.can_servo import CanServoDriver
from rtctl.config.hardware import DriverSettings
from rtctl.core.hal import Backend, BackendSinks, HardwareBase
from rtctl.protocol.bus import open_bus
from rtctl.protocol.codec import load_protocol


def make_driver(
    settings: DriverSettings,
    bus: can.BusABC,
    now: Callable[[], float],
    sinks: BackendSinks,
    pump: Callable[[], None] | None = None,
) -> HardwareBase:
    """The driver of the protocol the settings name, on `bus`."""
    if settings.protocol == "cia402":
        from drivers.cia402_drive import Cia402Driver

        return Cia402Driver(bus, settings, now, sinks, pump)
    return CanServoDriver(
        bus,
        load_protocol(),
        counts_per_rev=settings.counts_per_rev,
        feedback_timeout_s=settings.can.feedback_timeout_s,
        now=now,
        frame_sink=sinks.frames,
        pump=pump,
    )


def open_can_backend(
    settings: DriverSettings, now: Callable[[], float], sinks: BackendSinks
) -> Backend:
    bus = open_bus(settings.can)
    driver = make_driver(settings, bus, now, sinks)

    def close() -> None:
        try:
            driver.shutdown()
        finally:
            time.sleep(0.001)  # let the last disabling frame leave before the socket closes
            bus.shutdown()

    return Backend(hardware=driver, close=close)
