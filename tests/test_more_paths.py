"""Paths not covered elsewhere: the direct backend (the benchmarks' floor), a differencing
encoder, the static friction model in closed loop, replay from the command line, and the
benchmark's pieces."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rtctl.telemetry import topics
from rtctl.telemetry.mcap_format import read_topic
from tests.conftest import run

GOLDEN = Path(__file__).parent / "data" / "golden-sine-pi-friction.mcap"


def test_direct_backend_matches_the_can_path_closely() -> None:
    """Same plant, no bus: only the protocol's quantisation separates the two."""
    over_can = run(None, "duration_s=5")
    direct = run(None, "duration_s=5", "backend=direct")
    assert direct.stats.stop_reason == "completed"
    assert direct.stats.mse == pytest.approx(over_can.stats.mse, rel=0.02)


def test_differencing_encoder_measures_through_its_counts(tmp_path: Path) -> None:
    counts = 4096
    result = run(
        tmp_path,
        "duration_s=2",
        "reference.kind=constant",
        "reference.value=0.5",
        f"encoder.counts_per_rev={counts}",
        "sim.encoder.velocity=difference",
        "sim.friction.kind=none",
        "observer.kind=none",
    )
    assert result.stats.stop_reason == "completed"
    control = read_topic(tmp_path / "run.mcap", topics.CONTROL)
    velocity = np.array([c["velocity"] for c in control[10:]])
    step = 2 * math.pi / counts / 1e-3  # one count per period, in rad/s
    # every measurement is a whole number of counts per period
    assert np.allclose(velocity / step, np.round(velocity / step), atol=1e-3)
    assert abs(velocity.mean() - 0.5) < 0.01  # and they average to the true velocity


def test_static_friction_in_closed_loop() -> None:
    free = run(None, "duration_s=20", "observer.kind=none", "sim.friction.kind=none")
    static = run(None, "duration_s=20", "observer.kind=none", "sim.friction.kind=stribeck")
    assert static.stats.stop_reason == "completed"
    assert static.stats.mse > 10 * free.stats.mse  # stiction at each reversal


def test_replay_command_line(tmp_path: Path) -> None:
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "rtctl",
            "replay",
            str(GOLDEN),
            "--rerun",
            f"save:{tmp_path / 'r.rrd'}",
        ],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("replayed 2500 cycles and 4 events")
    assert (tmp_path / "r.rrd").stat().st_size > 100_000
    bad = subprocess.run(
        [sys.executable, "-m", "rtctl", "replay", str(GOLDEN), "--rerun", "nope"],
        capture_output=True,
        text=True,
    )
    assert bad.returncode == 2
    assert bad.stderr == (
        "rtctl: replay: argument --rerun: expected off | spawn | connect[:URL] | "
        "save:PATH.rrd | serve[:PORT], found 'nope'\n"
    )


def test_bench_pieces_report_sane_figures() -> None:
    from rtctl.app.bench import lockstep_speed, logger_headroom

    # Which is faster is the bench's to report, not a test's to assert (wall clock).
    speed = lockstep_speed(0.5, 1)
    assert set(speed) == {"logging_on", "logging_off", "floor_no_can", "can_path_vs_floor"}
    assert all(math.isfinite(v) and v > 0 for v in speed.values())
    assert speed["can_path_vs_floor"] == pytest.approx(speed["floor_no_can"] / speed["logging_off"])
    logger = logger_headroom(cycles=2000)
    assert logger["dropped"] == 0 and logger["messages_per_cycle"] == pytest.approx(7, abs=0.1)
