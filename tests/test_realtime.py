"""Real-time settings, the overrun policy, other rates, and allocation in the hot loop."""

from __future__ import annotations

import gc
import os
import sys
import tracemalloc

import pytest

from rtctl.app import realtime
from rtctl.config import RealtimeConfig, load_config
from rtctl.core.clocks import LockstepClock
from rtctl.errors import ConfigError
from tests.conftest import config, run
from tests.test_loop import EchoHardware, _loop


@pytest.mark.skipif(os.geteuid() != 0, reason="SCHED_FIFO needs root")
def test_sched_fifo_and_affinity_are_applied_and_undone() -> None:
    before = os.sched_getscheduler(0), os.sched_getaffinity(0)
    report, restore = realtime.apply(RealtimeConfig(sched_fifo_priority=10, cpus=(0,)))
    try:
        assert os.sched_getscheduler(0) == os.SCHED_FIFO
        assert os.sched_getparam(0).sched_priority == 10
        assert os.sched_getaffinity(0) == {0}
        assert report == ["sched_fifo: SCHED_FIFO at priority 10", "cpus: pinned to [0]"]
    finally:
        restore()
    assert (os.sched_getscheduler(0), os.sched_getaffinity(0)) == before


def test_a_missing_privilege_is_reported_and_skipped(monkeypatch: pytest.MonkeyPatch) -> None:
    def refuse(*args: object) -> None:
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    report, restore = realtime.apply(RealtimeConfig(sched_fifo_priority=50))
    restore()
    assert report == ["sched_fifo: skipped (Operation not permitted)"]


def test_gc_and_switch_interval_are_restored() -> None:
    interval = sys.getswitchinterval()
    report, restore = realtime.apply(RealtimeConfig(gc="freeze", switch_interval_s=1e-4))
    assert gc.get_freeze_count() > 0 and sys.getswitchinterval() == pytest.approx(1e-4)
    restore()
    assert gc.get_freeze_count() == 0 and sys.getswitchinterval() == interval
    _, restore = realtime.apply(RealtimeConfig(gc="disable"))
    assert not gc.isenabled()
    restore()
    assert gc.isenabled()
    assert len(report) == 2


def test_nothing_is_applied_by_default() -> None:
    report, restore = realtime.apply(RealtimeConfig())
    restore()
    assert report == []


def test_consecutive_overruns_stop_safely() -> None:
    clock = LockstepClock()
    hw = EchoHardware()

    def slow(k: int) -> None:
        if k >= 3:
            clock.t += 0.011  # every cycle from 3 on takes 1.1 periods

    hw.on_read = slow
    loop, _ = _loop(hw, clock=clock, max_consecutive_overruns=4)
    stats = loop.run(100)
    assert stats.safe_stop and stats.stop_reason == "4 consecutive overruns (limit 4)"
    assert stats.overruns == 4


@pytest.mark.parametrize("rate", [250.0, 500.0, 2000.0])
def test_other_rates_run_the_paper_scenario(rate: float) -> None:
    """At each rate the observer still brings the error to the friction-free level of the
    same rate and noise (a paired comparison: noise is drawn per step, so rates differ)."""
    sets = ("duration_s=8", f"rate_hz={rate}", "reference.seed=2")
    observed = run(None, *sets)
    free = run(None, *sets, "observer.kind=none", "sim.friction.kind=none")
    assert observed.stats.stop_reason == "completed"
    assert observed.stats.cycles == round(8 * rate)
    assert observed.stats.mse <= 1.1 * free.stats.mse


def test_a_rate_the_bus_cannot_carry_is_refused() -> None:
    from rtctl.app import preflight

    with pytest.raises(ConfigError, match="at most 2124 Hz"):
        preflight.check(load_config(None, ["rate_hz=2200"]))
    preflight.check(load_config(None, ["rate_hz=2200", "can.bitrate=1000000", "rate_hz=2000"]))


def test_the_hot_loop_does_not_grow_memory() -> None:
    """Run the full stack (driver, simulated bus, rig device, loop) and measure net growth
    between two points well into the run: buffers are built at configure time, so what the
    cycle allocates it frees again."""
    from rtctl.app.run import execute

    cfg = config("duration_s=30")
    tracemalloc.start()
    growth: list[int] = []
    import rtctl.core.loop as loop_module

    original = loop_module.ControlLoop.run

    def measured(self: loop_module.ControlLoop, cycles: int) -> loop_module.LoopStats:
        original(self, 3000)  # warm up: first blocks, caches, lazily built frames
        first = tracemalloc.take_snapshot()
        original(self, 20000)
        second = tracemalloc.take_snapshot()
        growth.append(sum(s.size_diff for s in second.compare_to(first, "filename")))
        return self.stats

    loop_module.ControlLoop.run = measured  # type: ignore[method-assign]
    try:
        execute(cfg, None, record=False)
    finally:
        loop_module.ControlLoop.run = original  # type: ignore[method-assign]
        tracemalloc.stop()
    print(f"net growth over 20000 cycles: {growth[0]} bytes")
    assert growth and growth[0] < 64 * 1024, f"grew {growth[0]} bytes over 20000 cycles"


def test_cyclictest_histogram_parses_like_ours() -> None:
    from rtctl.app.bench import parse_cyclictest_histogram

    lines = ["# Histogram"] + [f"{b:06d} {1 if b < 100 else 0:06d}" for b in range(200)]
    lines += [
        "# Total: 000000102",
        "# Min Latencies: 00000",
        "# Avg Latencies: 00060",
        "# Max Latencies: 45000",
        "# Histogram Overflows: 00002",
    ]
    hist = parse_cyclictest_histogram("\n".join(lines))
    assert hist.n == 102
    assert hist.percentile(50) == pytest.approx(52, abs=1)
    assert hist.max == 45000.0 and hist.percentile(100) == 45000.0
    assert hist.at_least(1000) == 2  # the two overflows: later than any 1 kHz deadline
    assert hist.at_least(50) == 52 and hist.at_least(0) == 102


def test_the_loop_thread_asks_for_no_timer_slack_and_gets_its_own_back() -> None:
    """A normal thread's wake-ups may be delayed by its timer slack (50 µs by default) for
    the kernel to batch them; the loop asks for 1 ns, needing no privilege, and restores it."""
    import ctypes

    from rtctl.app.realtime import PR_GET_TIMERSLACK, apply
    from rtctl.config import RealtimeConfig

    libc = ctypes.CDLL("libc.so.6", use_errno=True)
    before = libc.prctl(PR_GET_TIMERSLACK, 0, 0, 0, 0)
    report, restore = apply(RealtimeConfig(timer_slack_ns=1))
    assert libc.prctl(PR_GET_TIMERSLACK, 0, 0, 0, 0) == 1
    assert report == []  # on by default: not worth a line
    restore()
    assert libc.prctl(PR_GET_TIMERSLACK, 0, 0, 0, 0) == before
    report, restore = apply(RealtimeConfig(timer_slack_ns=None))
    assert libc.prctl(PR_GET_TIMERSLACK, 0, 0, 0, 0) == before
    restore()
