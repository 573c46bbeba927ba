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
from rtctl.app import preflight, realtime
from rtctl.app.backends import open_backend
from rtctl.app.control import ControlServer
from rtctl.config import RunConfig, config_to_yaml
from rtctl.config.rerun_mode import RerunMode
from rtctl.core.clocks import LoopClock
from rtctl.core.controllers import ControllerStage
from rtctl.core.estimators import loop_bandwidth, make_estimator
from rtctl.core.hal import Backend, BackendSinks, LinkCounters, RowSink
from rtctl.core.loop import ControlLoop, LoopSinks, StopFlag
from rtctl.core.observers import Compensation, injection_budget
from rtctl.core.plant_model import plant_parameters
from rtctl.core.references import Reference, make_reference
from rtctl.core.retuning import ChangeFeed
from rtctl.core.stats import LoopStats
from rtctl.protocol.frames import frames_of
from rtctl.telemetry.recorder import FRAMES_PER_CYCLE, Recorder, RecorderStats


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
    command_resolution: float = 0.0  # the drive's smallest command step, command units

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
        step = self.command_resolution
        quantum = f"  command in steps of {step:.3g} ({self.config.protocol})" if step else ""
        return (
            f"{tracking}  cycles {s.cycles}  "
            f"overruns {s.overruns}  lost feedback {s.lost_feedback}  "
            f"log drops {drops}{quantum}  ({self.config.clock}, {self.wall_s:.2f} s wall, "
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
    frames = frames_of(config)
    return Recorder(
        out,
        {
            "config": config_to_yaml(config),
            "version": __version__,
            # the protocol's frames, their lengths and names: an analysis counts the bus load
            # of the protocol the file was recorded under, and names its frames, without the
            # DBC or the drive's dictionary
            "can_frames": orjson.dumps({str(fid): f.length for fid, f in frames.items()}).decode(),
            "can_frame_names": orjson.dumps(
                {str(fid): f.name for fid, f in frames.items()}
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


def _make_loop(
    config: RunConfig,
    backend: Backend,
    clock: LoopClock,
    parts: tuple[ControllerStage, Reference],
    recorder: Recorder | None,
    stop_flag: StopFlag,
    feed: ChangeFeed | None,
    cycles: RowSink | None = None,
) -> ControlLoop:
    """The loop over the configured hardware: the velocity estimate, the compensation held to
    what that estimate supports, and the sinks of the recorder (or `cycles` alone, where
    nothing is recorded)."""
    dt = config.period_s
    rad_per_count = 2.0 * math.pi / config.encoder.counts_per_rev
    plant = plant_parameters(config.plant)
    estimator = make_estimator(
        config.encoder.velocity_source,
        config.encoder.estimator.bandwidth_hz,
        rad_per_count,
        dt,
        plant,
        config.encoder.estimator.disturbance_ratio,
        loop_bandwidth(plant, config.controller.kp),
    )
    budget = injection_budget(plant.inertia, estimator.bandwidth) if estimator else math.inf
    sinks = (
        LoopSinks(recorder.cycle, recorder.event, recorder.param, recorder.failure)
        if recorder
        else LoopSinks(cycles=cycles)
    )
    stage, reference = parts
    return ControlLoop(
        backend.hardware,
        stage,
        Compensation.of(config.observer, budget),
        reference,
        clock,
        dt,
        estimator=estimator,
        true_velocity=backend.true_velocity,
        sinks=sinks,
        safety=config.safety,
        rad_per_count=rad_per_count,
        max_consecutive_overruns=config.realtime.max_consecutive_overruns,
        stop_flag=stop_flag,
        changes=feed,
    )


@dataclass
class _Opened:
    """What a run has opened so far, closed in reverse however the run ends."""

    feed: ChangeFeed | None = None
    recorder: Recorder | None = None
    backend: Backend | None = None
    server: ControlServer | None = None
    stats: LoopStats = field(default_factory=lambda: LoopStats(stop_reason="not started"))

    def close(self, abort_recording: Callable[[], bool]) -> tuple[RecorderStats | None, float]:
        """The live changes refused, the amplifier disabled, then the file finished: the
        recorder's stats and how long it took to drain."""
        if self.feed is not None:
            self.feed.close(f"the run ended ({self.stats.stop_reason})")
        if self.server is not None:
            self.server.close()
        try:
            if self.backend is not None:
                self.backend.close()  # disables the amplifier first
        finally:
            finished = self._finish_recording(abort_recording)
        return finished

    def _finish_recording(
        self, abort_recording: Callable[[], bool]
    ) -> tuple[RecorderStats | None, float]:
        if self.recorder is None:
            return None, 0.0
        drain0 = time.perf_counter()
        stats = self.recorder.close(abort_if=abort_recording)
        return stats, time.perf_counter() - drain0


def _event(recorder: Recorder | None, t: float, level: str, kind: str, message: str) -> None:
    if recorder is not None:
        recorder.event(t, level, kind, message)


def execute(
    config: RunConfig,
    out: Path | None,
    *,
    record: bool = True,
    control: Path | None = None,
    on_control: Callable[[Path], None] | None = None,
    cycles: RowSink | None = None,
) -> RunResult:
    """Run `config` to completion or to a stop; write the MCAP to `out` if recording.

    `cycles`: where nothing is recorded, handed each cycle's row (topics.CYCLE_RECORD) in
    memory, for a caller that simulates many short runs and reads a column or two of each.

    `control`: listen for live changes on this Unix socket (`on_control` is told once it
    listens). However the run ends (completed, a safe stop, a signal, an exception), the
    amplifier is disabled first and the recorder then finishes the file."""
    native.check_fresh()  # a compiled module older than its source would run old code
    preflight.check(config)  # what the schema cannot know, before anything moves
    stage = ControllerStage(config.controller)  # a bad class stops before anything moves
    retunable = callable(getattr(stage.controller, "retune", None))
    opened = _Opened()
    if config.schedule or control is not None:
        opened.feed = ChangeFeed(config, retunable_params=retunable)
    reference = make_reference(config.reference, config.period_s)
    lockstep = config.clock == "lockstep"
    result = RunResult(config, opened.stats, LinkCounters(), out, 0.0)
    with _Signals() as signals:
        wall0 = time.perf_counter()
        try:
            if record:
                assert out is not None
                from rtctl.telemetry.rerun_stream import serve_on_loopback

                rerun_mode, result.rerun_server, result.rerun_url = serve_on_loopback(
                    config.log.rerun_mode
                )
                opened.recorder = _make_recorder(config, out, lockstep, rerun_mode)
                opened.recorder.start()
            recorder = opened.recorder
            clock = realtime.make_clock(config, recorder.wait_for_room if recorder else None)
            sinks = (
                BackendSinks(recorder.can, recorder.plant, recorder.event)
                if recorder
                else BackendSinks()
            )
            backend = opened.backend = open_backend(config, clock.now, sinks, reference.initial())
            backend.hardware.configure()
            backend.hardware.activate()
            loop = _make_loop(
                config,
                backend,
                clock,
                (stage, reference),
                recorder,
                signals.flag,
                opened.feed,
                cycles,  # the loop's sinks where there is no recorder
            )
            result.stats = opened.stats = loop.stats
            _event(
                recorder,
                0.0,
                "info",
                "start",
                f"rtctl {__version__}: {config.backend} backend, {config.clock} "
                f"clock, {config.rate_hz:g} Hz, {config.duration_s:g} s",
            )
            if control is not None and opened.feed is not None:
                opened.server = ControlServer(control, opened.feed, clock.now)
                opened.server.start()
                _event(recorder, 0.0, "info", "control", f"listening on {control}")
                if on_control is not None:
                    on_control(control)
            result.realtime_report = _run_loop(config, backend, loop, recorder)
            result.interrupted = loop.stats.interrupted
            result.wall_s = time.perf_counter() - wall0
            result.link = backend.hardware.counters
            result.command_resolution = backend.hardware.command_resolution
            level = "error" if loop.stats.safe_stop else "info"
            link = orjson.dumps(dataclasses.asdict(result.link)).decode()
            _event(recorder, clock.now(), "info", "link", link)
            _event(recorder, clock.now(), level, "stop", loop.stats.stop_reason)
            result.extras = backend.extras
        finally:
            result.recorder, result.drain_s = opened.close(lambda: signals.count >= 2)
    return result


def _run_loop(
    config: RunConfig, backend: Backend, loop: ControlLoop, recorder: Recorder | None
) -> list[str]:
    """The loop's cycles under the real-time settings (undone after); what each did."""
    report, restore = realtime.apply_to_run(config, backend)
    if config.clock == "realtime" and (advice := realtime.left_on_the_table(config.realtime)):
        report.append(advice)
    for line in report:
        _event(recorder, 0.0, "info", "realtime", line)
    try:
        loop.run(config.cycles)
    finally:
        restore()
    return report
