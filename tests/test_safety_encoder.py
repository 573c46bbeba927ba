"""The encoder checks against the velocity the drive reports: a load oscillating within one
count (presliding under a small sine) is no frozen encoder; one that the velocity says moves
on while the count stands is."""

from __future__ import annotations

import math

from rtctl.config import SafetyConfig
from rtctl.core.hal import DriveState, Measurement, Status
from rtctl.core.safety import Supervisor

COUNT = 2.0 * math.pi / 4096
PERIOD = 1e-3


def _still(velocity_at: object, cycles: int) -> tuple[str | None, int]:
    """The reason and the cycle it came at, the count standing, the velocity as given."""
    supervisor = Supervisor(SafetyConfig(frozen_encoder_cycles=100), COUNT, PERIOD)
    m = Measurement(drive_state=DriveState.ENABLED, heartbeat_t=1e9, sample_interval_s=PERIOD)
    for k in range(cycles):
        m.velocity = velocity_at(k * PERIOD)  # type: ignore[operator]
        reason = supervisor.check(k * PERIOD, Status.OK, m)
        if reason is not None:
            return reason, k
    return None, cycles


def test_an_oscillation_within_a_count_is_no_frozen_encoder() -> None:
    # ±0.4 counts at 2 Hz: 1.6 counts of travel a period, 32 counts over ten seconds
    amplitude = 0.4 * COUNT * 2.0 * math.pi * 2.0
    reason, _ = _still(lambda t: amplitude * math.cos(2.0 * math.pi * 2.0 * t), 10_000)
    assert reason is None


def test_a_velocity_that_moves_on_while_the_count_stands_is_a_frozen_encoder() -> None:
    reason, k = _still(lambda t: 0.05, 10_000)
    assert reason is not None and reason.startswith("encoder frozen")
    # eight counts' worth of travel at 0.05 rad/s: the first cycle beyond it
    assert k == math.floor(8 * COUNT / (0.05 * PERIOD)) + 1
