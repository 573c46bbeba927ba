"""The `can` backend: the driver on a real bus (the rig), nothing simulated; and the one place
that builds the driver from its settings section, for this backend and the simulated one."""

from __future__ import annotations

import time
from collections.abc import Callable

import can

from drivers.can_servo import CanServoDriver
from rtctl.config.hardware import DriverSettings
from rtctl.core.hal import Backend, BackendSinks
from rtctl.protocol.bus import open_bus
from rtctl.protocol.codec import load_protocol


def make_driver(
    settings: DriverSettings,
    bus: can.BusABC,
    now: Callable[[], float],
    sinks: BackendSinks,
    pump: Callable[[], None] | None = None,
) -> CanServoDriver:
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
