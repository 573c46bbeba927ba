"""Lockstep never outruns its logger: the clock asks the recorder for room, and waits for it,
instead of letting a ring fill and drop records. Real time never waits (tested elsewhere:
a full ring drops and counts)."""

from __future__ import annotations

import os
import signal
import threading
import time
from pathlib import Path

import pytest

from rtctl.core.clocks import LockstepClock
from rtctl.protocol.codec import load_protocol
from rtctl.telemetry import topics
from rtctl.telemetry.recorder import FRAMES_PER_CYCLE, Recorder
from tests.conftest import run

CYCLE_ROW = (0.0,) * (len(topics.CYCLE_FIELDS) - 2)
PLANT_ROW = (0.0,) * (len(topics.PLANT_FIELDS) - 1)
FRAMES = tuple(f.frame_id for f in load_protocol().cycle_frames)


def test_the_clock_asks_for_pace_only_when_its_allowance_is_spent() -> None:
    asks = 0

    def pace() -> int:
        nonlocal asks
        asks += 1
        return 4

    clock = LockstepClock(pace=pace)
    asked_at = []
    for k in range(10):
        before = asks
        assert clock.wait_until(k * 1e-3) == k * 1e-3
        if asks > before:
            asked_at.append(k)
    assert asked_at == [0, 4, 8]


def _recorder(tmp_path: Path, capacity: int) -> Recorder:
    rec = Recorder(
        tmp_path / "paced.mcap",
        {"config": "", "version": ""},
        cycle_capacity=capacity,
        can_capacity=FRAMES_PER_CYCLE * capacity,
        with_plant=True,
        with_can=True,
        time_base_ns=0,
    )
    rec.start()
    return rec


def _produce(rec: Recorder, clock: LockstepClock, cycles: int) -> None:
    assert rec.plant is not None and rec.can is not None
    for k in range(cycles):
        t = clock.wait_until(k * 1e-3)
        rec.cycle.push(t, k, *CYCLE_ROW)
        rec.plant.push(t, *PLANT_ROW)
        for fid in FRAMES:
            rec.can.push(t, fid, 8, 1, b"\x01\x02\x03\x04\x05\x06\x07\x08")


def test_a_stalled_recorder_holds_lockstep_back_and_nothing_is_dropped(tmp_path: Path) -> None:
    """The recorder is frozen (SIGSTOP) while five times its ring's worth of cycles are
    produced; without pacing four fifths would be dropped."""
    rec = _recorder(tmp_path, capacity=1024)
    pid = rec._process.pid
    assert pid is not None
    os.kill(pid, signal.SIGSTOP)
    resumed = threading.Event()

    def resume() -> None:
        resumed.set()
        os.kill(pid, signal.SIGCONT)

    timer = threading.Timer(0.5, resume)
    timer.start()
    try:
        clock = LockstepClock(pace=rec.wait_for_room)
        _produce(rec, clock, 5000)
        assert resumed.is_set()  # the producer could not have finished while it was frozen
    finally:
        timer.cancel()
        os.kill(pid, signal.SIGCONT)
    stats = rec.close()
    assert stats.dropped == {"cycle": 0, "plant": 0, "can": 0}
    assert stats.messages[topics.CONTROL] == 5000
    assert stats.messages[topics.CAN] == 5000 * len(FRAMES)


def test_without_pacing_the_same_stall_drops_and_counts(tmp_path: Path) -> None:
    """The control experiment for the test above: the ring really is too small."""
    rec = _recorder(tmp_path, capacity=1024)
    pid = rec._process.pid
    assert pid is not None
    os.kill(pid, signal.SIGSTOP)
    try:
        _produce(rec, LockstepClock(), 5000)
    finally:
        os.kill(pid, signal.SIGCONT)
    stats = rec.close()
    assert stats.dropped["cycle"] == 5000 - 1024
    assert stats.messages[topics.CONTROL] == 1024


def test_a_dead_recorder_is_not_waited_for(tmp_path: Path) -> None:
    rec = _recorder(tmp_path, capacity=1024)
    assert rec._process.pid is not None
    os.kill(rec._process.pid, signal.SIGKILL)
    rec._process.join(5.0)
    clock = LockstepClock(pace=rec.wait_for_room)
    t0 = time.monotonic()
    _produce(rec, clock, 3000)  # returns: the pace gives way once the process is gone
    assert time.monotonic() - t0 < 60.0
    stats = rec.close()
    assert stats.dropped["cycle"] > 0


def test_lockstep_runs_are_paced_and_real_time_runs_are_not(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    calls: list[int] = []
    original = Recorder.wait_for_room

    def counted(self: Recorder) -> int:
        calls.append(1)
        return original(self)

    monkeypatch.setattr(Recorder, "wait_for_room", counted)
    result = run(tmp_path, "duration_s=4", "log.ring_seconds=0.001")
    assert result.recorder is not None and sum(result.recorder.dropped.values()) == 0
    assert result.recorder.messages[topics.CONTROL] == 4000
    assert len(calls) >= 4000 // 1024  # at least once per ring's worth of cycles
    calls.clear()
    run(
        tmp_path,
        "duration_s=0.2",
        "clock=realtime",
        "safety.max_lost_feedback=100000",
        "safety.heartbeat_timeout_s=1000",
        "sim.amplifier.command_timeout_s=10",
        name="rt.mcap",
    )
    assert calls == []
