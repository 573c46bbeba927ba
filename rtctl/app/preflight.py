"""Checks of a run's config that need more than the schema knows, made before anything moves:
the bus load of the protocol's cycle at the configured rate (the schema knows no protocol).
A failure is the config's own error, one line naming the key."""

from __future__ import annotations

import math

from rtctl.config import RunConfig
from rtctl.errors import ConfigError
from rtctl.protocol.busload import bus_load


def check_bus_load(config: RunConfig) -> None:
    """The cycle's frames at `rate_hz`, with worst-case bit stuffing, must fit the bitrate."""
    load = bus_load(config.rate_hz, config.can.bitrate)
    if load.worst_case > 1.0:
        raise ConfigError(
            "rate_hz",
            f"a rate the bus carries at {config.can.bitrate} bit/s "
            f"(at most {math.floor(load.max_rate_hz)} Hz)",
            config.rate_hz,
        )


def check(config: RunConfig) -> RunConfig:
    """Every check here; the config itself when it passes."""
    check_bus_load(config)
    return config
