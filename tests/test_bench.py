"""The benchmark's pieces: each reports figures of the right shape (how fast is the bench's to
report, not a test's to assert)."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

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


def _bench_breakaway(argument: str, value: str) -> subprocess.CompletedProcess[str]:
    tool = Path(__file__).resolve().parent.parent / "tools" / "bench_breakaway.py"
    return subprocess.run(
        [sys.executable, str(tool), argument, value], capture_output=True, text=True, timeout=120
    )


@pytest.mark.parametrize(
    ("argument", "value"),
    [
        ("--repeats", "0"),
        ("--repeats", "-3"),
        ("--repeats", "2.5"),
        ("--counts", "1"),
        ("--counts", "many"),
        ("--counts", str(1 << 25)),
    ],
)
def test_bench_breakaway_refuses_a_bad_argument_before_running(argument: str, value: str) -> None:
    done = _bench_breakaway(argument, value)
    assert done.returncode == 2
    assert f"argument {argument}: expected an integer" in done.stderr
    assert "build:" not in done.stdout  # nothing ran


@pytest.mark.parametrize(
    ("argument", "value"),
    [
        ("--exponent", "0"),
        ("--exponent", "-2"),
        ("--exponent", "nan"),
        ("--exponent", "square"),
        ("--sigma0", "0"),
        ("--sigma0", "-1000"),
        ("--sigma0", "inf"),
        ("--sigma0", "2e6"),
    ],
)
def test_bench_breakaway_refuses_a_bad_contact_before_running(argument: str, value: str) -> None:
    done = _bench_breakaway(argument, value)
    assert done.returncode == 2
    assert f"argument {argument}: expected a number" in done.stderr
    assert "build:" not in done.stdout  # nothing ran
