"""One run, wired from its config: reference, controller, observer, backend, recorder, loop."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

from rtctl import __version__
from rtctl.clocks import LockstepClock, LoopClock, RealtimeClock
from rtctl.config import RunConfig, config_to_yaml
from rtctl.control import PIController
from rtctl.hal import Backend, LinkCounters, backend_factory
from rtctl.loop import ControlLoop, LoopStats
from rtctl.observers import make_observer
from rtctl.recorder import Recorder, RecorderStats
from rtctl.references import make_reference

REALTIME_SPIN_S = 0.0003


@dataclass
class RunResult:
    config: RunConfig
    stats: LoopStats
    link: LinkCounters
    out: Path | None
    wall_s: float
    recorder: RecorderStats | None = None
    interrupted: bool = False
    extras: dict[str, object] = field(default_factory=dict)
    drain_s: float = 0.0  # after the loop: the recorder finishing what was still in the rings

    @property
    def simulated_s(self) -> float:
        return self.stats.cycles * self.config.period_s

    def summary(self) -> str:
        s = self.stats
        speed = self.simulated_s / self.wall_s if self.wall_s > 0 else float("nan")
        drops = sum(self.recorder.dropped.values()) if self.recorder else 0
        return (
            f"mse {s.mse:.4g}  max|error| {s.max_abs_error:.4g}  cycles {s.cycles}  "
            f"overruns {s.overruns}  lost feedback {s.lost_feedback}  "
            f"log drops {drops}  ({self.config.clock}, {self.wall_s:.2f} s wall, "
            f"{speed:.1f}x real time); stop: {s.stop_reason}"
        )

    def timing(self) -> str:
        s = self.stats
        return (
            f"timing: wake latency {s.wake_latency.summary()}; SYNC to feedback "
            f"{s.sync_to_feedback.summary()}; compute {s.compute.summary()}"
        )


def default_out_path() -> Path:
    stamp = time.strftime("%Y%m%d-%H%M%S")
    return Path.cwd() / "runs" / f"rtctl-{stamp}.mcap"


def _recorder_capacity(config: RunConfig) -> int:
    return max(1024, round(config.log.ring_seconds * config.rate_hz))


def execute(config: RunConfig, out: Path | None, *, record: bool = True) -> RunResult:
    """Run `config` to completion (or a stop); write the MCAP to `out` if recording."""
    dt = config.period_s
    reference = make_reference(config.reference, dt)
    lockstep = config.clock == "lockstep"
    clock: LoopClock = LockstepClock() if lockstep else RealtimeClock(REALTIME_SPIN_S)
    recorder: Recorder | None = None
    if record:
        assert out is not None
        capacity = _recorder_capacity(config)
        recorder = Recorder(
            out,
            {"config": config_to_yaml(config), "version": __version__},
            cycle_capacity=capacity,
            can_capacity=8 * capacity,
            with_plant=config.backend == "sim",
            with_can=config.log.can_frames,
            time_base_ns=0 if lockstep else time.time_ns(),
        )
        recorder.start()
    backend: Backend | None = None
    interrupted = False
    wall0 = time.perf_counter()
    loop: ControlLoop | None = None
    try:
        factory = backend_factory(config.backend)
        backend = factory(
            config,
            clock.now,
            recorder.can if recorder else None,
            recorder.plant if recorder else None,
            reference.initial(),
        )
        hw = backend.hardware
        hw.configure()
        hw.activate()
        loop = ControlLoop(
            hw,
            PIController(
                config.controller.kp, config.controller.ki, config.controller.output_limit
            ),
            make_observer(config.observer),
            reference,
            clock,
            dt,
            cycle_sink=recorder.cycle if recorder else None,
            events=recorder.event if recorder else None,
            max_lost_feedback=config.safety.max_lost_feedback,
        )
        if recorder:
            recorder.event(
                0.0,
                "info",
                "start",
                f"rtctl {__version__}: {config.backend} backend, {config.clock} "
                f"clock, {config.rate_hz:g} Hz, {config.duration_s:g} s",
            )
        try:
            loop.run(config.cycles)
        except KeyboardInterrupt:
            interrupted = True
            loop.stats.stop_reason = "interrupted"
        wall = time.perf_counter() - wall0
        stats = loop.stats
        if recorder:
            level = "info" if stats.stop_reason in ("completed", "interrupted") else "error"
            recorder.event(clock.now(), level, "stop", stats.stop_reason)
        link = hw.counters
        extras = backend.extras
    finally:
        if backend is not None:
            backend.close()  # disables the amplifier first
        drain0 = time.perf_counter()
        rec_stats = recorder.close() if recorder else None
        drain = time.perf_counter() - drain0
    return RunResult(config, stats, link, out, wall, rec_stats, interrupted, extras, drain)
