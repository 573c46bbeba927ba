"""The `can` backend: the driver on a real bus (the rig), nothing simulated."""

from __future__ import annotations

import time
from collections.abc import Callable

from drivers.bus import open_bus
from drivers.can_servo import CanServoDriver
from rtctl.config import RunConfig
from rtctl.hal import Backend, FrameSink, RowSink
from rtctl.protocol import load_protocol


def open_can_backend(
    config: RunConfig,
    now: Callable[[], float],
    frame_sink: FrameSink | None,
    plant_sink: RowSink | None,
    initial_velocity: float,
) -> Backend:
    del plant_sink, initial_velocity  # a real rig has no plant to log or to start
    bus = open_bus(config.can)
    driver = CanServoDriver(
        bus,
        load_protocol(),
        counts_per_rev=config.encoder.counts_per_rev,
        velocity_source=config.encoder.velocity_source,
        period_s=config.period_s,
        feedback_timeout_s=config.can.feedback_timeout_s,
        now=now,
        frame_sink=frame_sink,
    )

    def close() -> None:
        try:
            driver.shutdown()
        finally:
            time.sleep(0.001)  # let the last disabling frame leave before the socket closes
            bus.shutdown()

    return Backend(hardware=driver, close=close)
