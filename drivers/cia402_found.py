"""What a CiA 402 bring-up found, set and read back (the cycle is built from it), and the
lines `rtctl check` shows of it."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Final

from rtctl.config.cia402_settings import Cia402Config
from rtctl.core.hal import BringUpStep, Supervision
from rtctl.protocol import cia402 as co


@dataclass
class BringUp:
    """What bring-up found, set and read back: the cycle is built from it."""

    node_id: int
    device_type: int = 0
    identity: dict[str, int] = field(default_factory=dict)
    supported_modes: int | None = None
    rated_torque_mnm: float = 0.0
    max_torque_permille: int = 32767
    rpdo: co.PdoCodec | None = None
    tpdos: tuple[co.PdoCodec, ...] = ()
    heartbeat_producer_ms: int = 0
    heartbeat_consumer: bool = False
    steps: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)  # what the drive lacked and how it was met
    frames: int = 0
    bits: int = 0
    wall_s: float = 0.0
    stage: str = ""  # the check line of the step under way (LINES)
    done: list[str] = field(default_factory=list)  # each step's line, as each completed
    found: dict[str, str] = field(default_factory=dict)  # a line's findings, in words

    def bus_seconds(self, bitrate: int) -> float:
        """The set-up's frames at the bitrate: what it cost the bus."""
        return self.bits / bitrate

    def locate(self, name: str) -> tuple[int, int]:
        """(which TPDO, where in it) a received object sits, or (-1, -1)."""
        for k, codec in enumerate(self.tpdos):
            at = codec.index(name)
            if at >= 0:
                return k, at
        return -1, -1

    def supervision(self, cfg: Cia402Config) -> Supervision:
        """What the drive was set up to do on its own: its heartbeat, its watch on ours."""
        consumer = cfg.heartbeat_consumer_ms if self.heartbeat_consumer else 0
        return Supervision(
            self.heartbeat_producer_ms / 1e3,
            "0x1017 set to",
            f"the drive's heartbeat producer (0x1017, cia402.heartbeat_producer_ms; frame "
            f"0x{co.HEARTBEAT_BASE + self.node_id:X})",
            "commands and the controller's heartbeat stopped",
            consumer / 1e3 if consumer else None,
            "the drive's heartbeat consumer (0x1016, cia402.heartbeat_consumer_ms)",
        )


# The lines `rtctl check` shows of a bring-up, in its order, and on failure what to look at.
LINES: Final = {
    "dictionary": "cia402.eds: the drive's own EDS or DCF, from its vendor",
    "node": "the drive's power, its node id (cia402.node_id), can.bitrate and the termination "
    "(120 Ω at both ends)",
    "identity": "cia402.node_id: the node that answers there is no CiA 402 drive",
    "modes": "the drive's firmware: cyclic synchronous torque (mode 10) is an option on some",
    "mapping": "the object and abort code named, against the drive's manual on its PDOs "
    "(cia402.rpdo, cia402.tpdos)",
    "bring-up": "the object named, against the drive's manual",
}


def report(result: BringUp, error: str | None) -> list[BringUpStep]:
    """The bring-up as check lines: each line whose steps all completed passes with what was
    found; the line whose step failed fails with the error; lines not reached are left out."""
    steps = []
    for line, hint in LINES.items():
        if error is not None and line == result.stage:
            # an error that says what to look at already needs no second hint
            steps.append(BringUpStep(line, False, error, "" if "look at" in error else hint))
        elif line in result.done and (error is None or line != "bring-up"):
            steps.append(BringUpStep(line, True, result.found.get(line, "done")))
    return steps
