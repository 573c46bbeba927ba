"""`rtctl sim-rig`: the simulated rig as its own process on a bus other processes share, so the
controller (`rtctl run` or `rtctl check` with `backend: can`) and the rig run apart, hardware in
the loop in the strict sense: a SocketCAN channel (vcan0, or two adapters wired together), or
python-can's `udp_multicast` between processes of one host.

The rig speaks the config's protocol (testbed or cia402) in real time: its plant advances by
the elapsed time between SYNCs. It runs until SIGINT or SIGTERM, or for `--duration`, and says
what it saw.
"""

from __future__ import annotations

import dataclasses
import signal
import threading
import time
from collections.abc import Callable
from types import FrameType

from rtctl.app import preflight
from rtctl.app.backends import open_simulated_rig
from rtctl.config import RunConfig
from rtctl.config.hardware import SimulationSettings
from rtctl.core.hal import BackendSinks
from rtctl.errors import ConfigError

IN_PROCESS = ("virtual", "lockstep")  # buses no other process can join


def check_shared_bus(config: RunConfig) -> None:
    if config.can.interface in IN_PROCESS:
        raise ConfigError(
            "can.interface",
            "a bus another process can join (socketcan, udp_multicast, an adapter's "
            "interface); python-can's virtual bus lives inside one process",
            config.can.interface,
        )


def serve(
    config: RunConfig,
    duration_s: float | None,
    stop: threading.Event | None = None,
    say: Callable[[str], None] = print,
) -> dict[str, int]:
    """Serve the simulated rig until `stop` is set or `duration_s` passes; its counters."""
    check_shared_bus(config)
    config = dataclasses.replace(config, clock="realtime")  # apart, nothing is in lockstep
    preflight.check(config)
    stop = stop or threading.Event()
    start = time.monotonic()
    rig = open_simulated_rig(
        SimulationSettings.of(config, 0.0), lambda: time.monotonic() - start, BackendSinks()
    )
    thread = threading.Thread(
        target=rig.device.serve_forever, args=(stop,), kwargs={"poll_s": 0.005}, daemon=True
    )
    try:
        thread.start()
        say(
            f"rtctl sim-rig: the simulated {config.protocol} rig on {config.can.interface} "
            f"{config.can.channel} at {config.can.bitrate} bit/s, in real time; "
            + (f"for {duration_s:g} s" if duration_s is not None else "until Ctrl-C")
        )
        stop.wait(duration_s)
    finally:
        stop.set()
        thread.join(timeout=1.0)
        rig.close()
    counters = {k: v for k, v in dataclasses.asdict(rig.device.counters).items() if v}
    say("sim-rig: " + (", ".join(f"{k} {v}" for k, v in counters.items()) or "no frames seen"))
    return counters


def run_sim_rig(config: RunConfig, duration_s: float | None) -> int:
    """The command: served until a signal or the duration; 0 when it ended that way."""
    stop = threading.Event()

    def on_signal(signum: int, frame: FrameType | None) -> None:
        del signum, frame
        stop.set()

    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, on_signal)
    counters = serve(config, duration_s, stop)
    return 1 if counters.get("unsafe_commands") else 0
