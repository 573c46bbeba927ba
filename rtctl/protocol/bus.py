"""Opening a python-can bus from rtctl's settings, with explicit arguments only.

Both ends use it: the driver (drivers/) and the simulated rig device (sim/), which must not
import each other.

`ignore_config=True` keeps a user's ~/.canrc or CAN_* environment variables from leaking into
the rig's bus settings: what the config file says is what the bus gets.
"""

from __future__ import annotations

from typing import Any

import can

from rtctl.config import CanConfig
from rtctl.errors import HardwareError

# Interfaces where a bitrate is set by the OS (ip link) or meaningless, not by python-can.
_NO_BITRATE = {"socketcan", "virtual"}


def bus_arguments(cfg: CanConfig) -> dict[str, Any]:
    args: dict[str, Any] = {
        "interface": cfg.interface,
        "channel": cfg.channel,
        "ignore_config": True,
        "receive_own_messages": False,
    }
    if cfg.interface not in _NO_BITRATE:
        args["bitrate"] = cfg.bitrate
    return args


def open_bus(cfg: CanConfig) -> can.BusABC:
    try:
        return can.Bus(**bus_arguments(cfg))
    except (can.CanError, OSError, ValueError, ImportError) as exc:
        raise HardwareError(f"cannot open CAN bus {cfg.interface}:{cfg.channel}: {exc}") from None
