"""A run's clock, and the operating-system settings for a real-time run, applied to the loop's
thread before the first cycle and undone afterwards. Each is reported; one that needs a
privilege the process lacks is reported as skipped and the run goes on without it."""

from __future__ import annotations

import ctypes
import ctypes.util
import functools
import gc
import os
import sys
from collections.abc import Callable

from rtctl.config import RealtimeConfig, RunConfig
from rtctl.core.clocks import LockstepClock, LoopClock, RealtimeClock
from rtctl.core.hal import Backend

MCL_CURRENT, MCL_FUTURE = 1, 2
PR_SET_TIMERSLACK, PR_GET_TIMERSLACK = 29, 30


def _libc() -> ctypes.CDLL:
    return ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)


def _timer_slack(ns: int) -> int | None:
    """Set the calling thread's timer slack; the one it had, or None where prctl fails."""
    libc = _libc()
    previous = int(libc.prctl(PR_GET_TIMERSLACK, 0, 0, 0, 0))
    if previous < 0 or libc.prctl(PR_SET_TIMERSLACK, ns, 0, 0, 0) != 0:
        return None
    return previous


def _mlockall() -> str:
    libc = _libc()
    if libc.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
        err = ctypes.get_errno()
        return f"mlockall: skipped ({os.strerror(err)})"
    return "mlockall: memory locked"


def _munlockall() -> None:
    libc = _libc()
    libc.munlockall()


def left_on_the_table(cfg: RealtimeConfig) -> str | None:
    """Said once at the start of a real-time run that sets no real-time option at all."""
    if cfg != RealtimeConfig(timer_slack_ns=cfg.timer_slack_ns):
        return None
    return (
        "no realtime.* option is set: the loop sleeps under the normal scheduler, and its p99 "
        "wake latency is that of any process (rtctl bench: ~155 µs on a quiet 2-core host "
        "against a few µs with sched_fifo_priority, cpus and spin_s; config/rig.yaml sets "
        "them all)"
    )


def apply(
    cfg: RealtimeConfig, helper_threads: tuple[int, ...] = ()
) -> tuple[list[str], Callable[[], None]]:
    """Apply the settings to the calling thread (the loop's) and to `helper_threads` (native
    thread ids, e.g. the simulated rig's device thread, which stands in for hardware and must
    not wait behind the loop); return one report line per setting asked for, and the function
    that undoes them."""
    report: list[str] = []
    undo: list[Callable[[], None]] = []
    threads = (0, *helper_threads)
    if cfg.sched_fifo_priority:
        try:
            for tid in threads:
                before = os.sched_getscheduler(tid), os.sched_getparam(tid)
                os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(cfg.sched_fifo_priority))
                undo.append(functools.partial(os.sched_setscheduler, tid, *before))
            report.append(f"sched_fifo: SCHED_FIFO at priority {cfg.sched_fifo_priority}")
        except OSError as exc:
            report.append(f"sched_fifo: skipped ({exc.strerror})")
    if cfg.cpus is not None:
        try:
            for tid in threads:
                previous = os.sched_getaffinity(tid)
                os.sched_setaffinity(tid, set(cfg.cpus))
                undo.append(functools.partial(os.sched_setaffinity, tid, previous))
            report.append(f"cpus: pinned to {sorted(cfg.cpus)}")
        except OSError as exc:
            report.append(f"cpus: skipped ({exc.strerror})")
    if cfg.mlockall:
        line = _mlockall()
        report.append(line)
        if line.endswith("locked"):
            undo.append(_munlockall)
    if cfg.gc == "freeze":
        gc.collect()
        gc.freeze()  # what exists now is never scanned again: collections stay short
        report.append("gc: collected, then froze the objects built at start")
        undo.append(gc.unfreeze)
    elif cfg.gc == "disable":
        gc.disable()
        report.append("gc: disabled for the run")
        undo.append(gc.enable)
    if cfg.spin_s:
        report.append(f"spin: busy-wait the last {cfg.spin_s * 1e6:.0f} µs before each deadline")
    if cfg.timer_slack_ns is not None:
        # Not reported: on by default, it costs nothing and needs no privilege.
        previous_slack = _timer_slack(cfg.timer_slack_ns)
        if previous_slack is not None:
            restore_slack = previous_slack

            def put_back_slack() -> None:
                _timer_slack(restore_slack)

            undo.append(put_back_slack)
    if cfg.switch_interval_s is not None:
        previous_interval = sys.getswitchinterval()
        sys.setswitchinterval(cfg.switch_interval_s)
        report.append(f"switch interval: {cfg.switch_interval_s * 1e6:.0f} µs")
        undo.append(lambda: sys.setswitchinterval(previous_interval))

    def restore() -> None:
        for step in reversed(undo):
            step()

    return report, restore


def make_clock(config: RunConfig, pace: Callable[[], int] | None = None) -> LoopClock:
    """A run's clock, as `rtctl run` and `rtctl check` build it: virtual time in lockstep
    (held back by `pace`, the recorder's room, where one is given), monotonic time on the
    rig with the config's spin window."""
    if config.clock == "lockstep":
        return LockstepClock(pace)
    return RealtimeClock(config.realtime.spin_s)


def apply_to_run(config: RunConfig, backend: Backend) -> tuple[list[str], Callable[[], None]]:
    """`apply` for the loop's thread and the threads the backend runs (the simulated rig's
    device thread stands in for hardware and must not wait behind the loop)."""
    helpers = tuple(t.native_id for t in backend.threads if t.native_id is not None)
    return apply(config.realtime, helpers)
