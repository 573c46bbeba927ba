"""The `can` backend: the driver on a real bus (the rig), nothing simulated; and the one place
that builds the driver from a run's config, for this backend and the simulated one alike."""

from __future__ import annotations

import time
from collections.abc import Callable

import can

from drivers.can_servo import CanServoDriver
from rtctl.config import RunConfig
from rtctl.core.hal import Backend, FrameSink, RowSink
from rtctl.protocol.bus import open_bus
from rtctl.protocol.codec import load_protocol


def make_driver(
    config: RunConfig,
    bus: can.BusABC,
    now: Callable[[], float],
    frame_sink: FrameSink | None,
    pump: Callable[[], None] | None = None,
) -> CanServoDriver:
    return CanServoDriver(
        bus,
        load_protocol(),
        counts_per_rev=config.encoder.counts_per_rev,
        feedback_timeout_s=config.can.feedback_timeout_s,
        now=now,
        frame_sink=frame_sink,
        pump=pump,
    )


def open_can_backend(
    config: RunConfig,
    now: Callable[[], float],
    frame_sink: FrameSink | None,
    plant_sink: RowSink | None,
    initial_velocity: float,
) -> Backend:
    del plant_sink, initial_velocity  # a real rig has no plant to log or to start
    bus = open_bus(config.can)
    driver = make_driver(config, bus, now, frame_sink)

    def close() -> None:
        try:
            driver.shutdown()
        finally:
            time.sleep(0.001)  # let the last disabling frame leave before the socket closes
            bus.shutdown()

    return Backend(hardware=driver, close=close)
