"""One run, wired from its config: reference, controller, observer, backend, recorder, loop."""

from __future__ import annotations

import dataclasses
import math
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import orjson

from rtctl import __version__, native
from rtctl.app import realtime
from rtctl.app.backends import open_backend
from rtctl.app.control import ControlServer
from rtctl.config import RunConfig, config_to_yaml
from rtctl.core.clocks import LockstepClock, LoopClock, RealtimeClock
from rtctl.core.controllers import make_controller
from rtctl.core.estimators import loop_bandwidth, make_estimator
from rtctl.core.hal import Backend, BackendSinks, LinkCounters
from rtctl.core.loop import ControlLoop, LoopStats, StopFlag
from rtctl.core.observers import injection_budget, make_observer
from rtctl.core.plant_model import plant_parameters
from rtctl.core.references import make_reference
from rtctl.core.retuning import ChangeFeed
from rtctl.protocol.codec import load_protocol
from rtctl.telemetry.recorder import FRAMES_PER_CYCLE, Recorder, RecorderStats
from rtctl.telemetry.rerun_mode import RerunMode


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
    realtime_report: list[str] = field(default_factory=list)  # what each realtime.* did
    rerun_url: str | None = None  # where viewers connect, with --rerun serve
    rerun_server: object | None = None  # the server process started for --rerun serve

    @property
    def simulated_s(self) -> float:
        return self.stats.cycles * self.config.period_s

    def summary(self) -> str:
        s = self.stats
        speed = self.simulated_s / self.wall_s if self.wall_s > 0 else float("nan")
        drops = sum(self.recorder.dropped.values()) if self.recorder else 0
        if math.isnan(s.true_mse):
            tracking = (
                f"mse {s.mse:.4g}  max|error| {s.max_abs_error:.4g} (measured: no truth on a rig)"
            )
        else:
            tracking = (
                f"mse {s.true_mse:.4g}  max|error| {s.max_abs_true_error:.4g} (true velocity; "
                f"measured: mse {s.mse:.4g}, max {s.max_abs_error:.4g})"
            )
        return (
            f"{tracking}  cycles {s.cycles}  "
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


class _Signals:
    """SIGINT/SIGTERM handling for a run. The handler only records the request: the loop sees
    it at its next cycle and stops there, and everything after (disabling the amplifier first)
    runs as for a completed run. A second signal makes the recorder stop without draining
    (what it flushed stays on disk)."""

    def __init__(self) -> None:
        self.count = 0
        self.flag = StopFlag()
        self._previous: dict[int, object] = {}

    def _handle(self, signum: int, frame: object) -> None:
        self.count += 1
        if not self.flag.reason:
            self.flag.reason = f"stopped by {signal.Signals(signum).name}"

    def __enter__(self) -> _Signals:
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc: object) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)  # type: ignore[arg-type]


def _make_recorder(config: RunConfig, out: Path, lockstep: bool, rerun: RerunMode) -> Recorder:
    capacity = _recorder_capacity(config)
    return Recorder(
        out,
        {
            "config": config_to_yaml(config),
            "version": __version__,
            # the protocol's frames and their lengths: an analysis counts the bus load of the
            # protocol the file was recorded under, without loading a DBC
            "can_frames": orjson.dumps(
                {str(fid): n for fid, n in load_protocol().lengths.items()}
            ).decode(),
        },
        cycle_capacity=capacity,
        can_capacity=FRAMES_PER_CYCLE * capacity,
        with_plant=config.backend != "can",
        with_can=config.log.can_frames,
        time_base_ns=0 if lockstep else time.time_ns(),
        rerun=rerun,
        recording_name=out.stem,
        nice=config.log.recorder_nice,
    )


def execute(
    config: RunConfig,
    out: Path | None,
    *,
    record: bool = True,
    control: Path | None = None,
    on_control: Callable[[Path], None] | None = None,
) -> RunResult:
    """Run `config` to completion or to a stop; write the MCAP to `out` if recording.

    `control`: listen for live changes on this Unix socket (`on_control` is told once it
    listens). However the run ends (completed, a safe stop, a signal, an exception), the
    amplifier is disabled first and the recorder then finishes the file."""
    native.check_fresh()  # a compiled module older than its source would run old code
    dt = config.period_s
    controller = make_controller(config.controller)  # a bad class stops before anything moves
    feed = (
        ChangeFeed(config, retunable_params=callable(getattr(controller, "retune", None)))
        if config.schedule or control is not None
        else None
    )
    reference = make_reference(config.reference, dt)
    lockstep = config.clock == "lockstep"
    clock: LoopClock = LockstepClock() if lockstep else RealtimeClock(config.realtime.spin_s)
    with _Signals() as signals:
        recorder: Recorder | None = None
        rerun_url: str | None = None
        rerun_server: object | None = None
        if record:
            assert out is not None
            from rtctl.telemetry.rerun_stream import serve_on_loopback

            rerun_mode, rerun_server, rerun_url = serve_on_loopback(config.log.rerun_mode)
            recorder = _make_recorder(config, out, lockstep, rerun_mode)
            recorder.start()
            if isinstance(clock, LockstepClock):
                clock.pace = recorder.wait_for_room
        backend: Backend | None = None
        server: ControlServer | None = None
        interrupted = False
        wall0 = time.perf_counter()
        drain = 0.0
        rec_stats: RecorderStats | None = None
        stats = LoopStats(stop_reason="not started")
        link = LinkCounters()
        extras: dict[str, object] = {}
        report: list[str] = []
        wall = 0.0
        try:
            sinks = (
                BackendSinks(recorder.can, recorder.plant, recorder.event)
                if recorder
                else BackendSinks()
            )
            backend = open_backend(config, clock.now, sinks, reference.initial())
            hw = backend.hardware
            hw.configure()
            hw.activate()
            plant = plant_parameters(config.plant)
            estimator = make_estimator(
                config.encoder.velocity_source,
                config.encoder.estimator.bandwidth_hz,
                2.0 * math.pi / config.encoder.counts_per_rev,
                dt,
                plant,
                config.encoder.estimator.disturbance_ratio,
                loop_bandwidth(plant, config.controller.kp),
            )
            budget = injection_budget(plant.inertia, estimator.bandwidth) if estimator else math.inf
            loop = ControlLoop(
                hw,
                controller,
                make_observer(config.observer, budget),
                reference,
                clock,
                dt,
                estimator=estimator,
                injection_budget=budget,
                true_velocity=backend.true_velocity,
                output_limit=config.controller.output_limit,
                controller_name=config.controller.kind,
                cycle_sink=recorder.cycle if recorder else None,
                events=recorder.event if recorder else None,
                safety=config.safety,
                rad_per_count=2.0 * math.pi / config.encoder.counts_per_rev,
                should_stop=recorder.failure if recorder else None,
                max_consecutive_overruns=config.realtime.max_consecutive_overruns,
                stop_flag=signals.flag,
                changes=feed,
                params=recorder.param if recorder else None,
            )
            if recorder:
                recorder.event(
                    0.0,
                    "info",
                    "start",
                    f"rtctl {__version__}: {config.backend} backend, {config.clock} "
                    f"clock, {config.rate_hz:g} Hz, {config.duration_s:g} s",
                )
            stats = loop.stats
            if control is not None and feed is not None:
                server = ControlServer(control, feed, clock.now)
                server.start()
                if recorder:
                    recorder.event(0.0, "info", "control", f"listening on {control}")
                if on_control is not None:
                    on_control(control)
            helpers = tuple(t.native_id for t in backend.threads if t.native_id is not None)
            report, restore = realtime.apply(config.realtime, helpers)
            if config.clock == "realtime" and (
                advice := realtime.left_on_the_table(config.realtime)
            ):
                report.append(advice)
            for line in report:
                if recorder:
                    recorder.event(0.0, "info", "realtime", line)
            try:
                loop.run(config.cycles)
            finally:
                restore()
            interrupted = stats.interrupted
            wall = time.perf_counter() - wall0
            link = hw.counters
            if recorder:
                level = "error" if stats.safe_stop else "info"
                recorder.event(
                    clock.now(), "info", "link", orjson.dumps(dataclasses.asdict(link)).decode()
                )
                recorder.event(clock.now(), level, "stop", stats.stop_reason)
            extras = backend.extras
        finally:
            if feed is not None:
                feed.close(f"the run ended ({stats.stop_reason})")
            if server is not None:
                server.close()
            try:
                if backend is not None:
                    backend.close()  # disables the amplifier first
            finally:
                if recorder is not None:
                    drain0 = time.perf_counter()
                    rec_stats = recorder.close(abort_if=lambda: signals.count >= 2)
                    drain = time.perf_counter() - drain0
    result = RunResult(
        config, stats, link, out, wall, rec_stats, interrupted, extras, drain, report
    )
    result.rerun_url = rerun_url
    result.rerun_server = rerun_server
    return result
