"""Checks of a run's config that need more than the schema knows, made before anything moves:
the protocol's PDOs fit their frames, and its cycle at the configured rate fits the bus (the
schema knows no protocol). A failure is the config's own error, one line naming the key."""

from __future__ import annotations

import math

from rtctl.config import RunConfig
from rtctl.errors import ConfigError
from rtctl.protocol.busload import arithmetic, bus_load, pdo_bytes, traffic_of

MAX_PDO_BYTES = 8  # a classic CAN frame's payload: 64 bits


def check_pdo_sizes(config: RunConfig) -> None:
    """Each CiA 402 PDO's mapped objects in one classic frame."""
    if config.protocol != "cia402":
        return
    cfg = config.cia402
    pdos = {"cia402.rpdo": cfg.rpdo} | {f"cia402.tpdos[{k}]": t for k, t in enumerate(cfg.tpdos)}
    for key, names in pdos.items():
        size = pdo_bytes(names)
        if size > MAX_PDO_BYTES:
            raise ConfigError(
                key,
                f"objects of 64 bits at most in all (a CAN frame's payload); these take {8 * size}",
                list(names),
            )


def check_bus_load(config: RunConfig) -> None:
    """The cycle's frames at `rate_hz`, with worst-case bit stuffing, within can.max_bus_load."""
    traffic = traffic_of(config)
    bitrate, share = config.can.bitrate, config.can.max_bus_load
    load = bus_load(config.rate_hz, bitrate, traffic)
    if load.worst_case > share:
        most = load.max_rate_within(share, traffic, bitrate)
        raise ConfigError(
            "rate_hz",
            f"a rate whose worst-case bus load is within can.max_bus_load = {share:g} (at most "
            f"{math.floor(most)} Hz): {arithmetic(config.rate_hz, bitrate, traffic)}",
            config.rate_hz,
        )


def check(config: RunConfig) -> RunConfig:
    """Every check here; the config itself when it passes."""
    check_pdo_sizes(config)
    check_bus_load(config)
    return config
