"""The benchmark's pieces: each reports figures of the right shape (how fast is the bench's to
report, not a test's to assert)."""

from __future__ import annotations

import math

import pytest


def test_bench_pieces_report_sane_figures() -> None:
    from rtctl.app.bench import lockstep_speed, logger_headroom

    # Which is faster is the bench's to report, not a test's to assert (wall clock).
    speed = lockstep_speed(0.5, 1)
    assert set(speed) == {"logging_on", "logging_off", "floor_no_can", "can_path_vs_floor"}
    assert all(math.isfinite(v) and v > 0 for v in speed.values())
    assert speed["can_path_vs_floor"] == pytest.approx(speed["floor_no_can"] / speed["logging_off"])
    logger = logger_headroom(cycles=2000)
    assert logger["dropped"] == 0 and logger["messages_per_cycle"] == pytest.approx(7, abs=0.1)
