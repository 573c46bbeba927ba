"""The run's settings as frozen dataclasses; the defaults are the paper scenario (config/sim.yaml).

Every field carries its range and unit (`setting`), checked once by `rtctl.config.schema`.
Units: SI, velocities in rad/s at the load, commands in the plant's input unit (N·m for the
`paper` plant, volts for `srv02`). The physics' sections are rtctl.config.models', the
simulated rig's rtctl.config.sim_settings'.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal

from rtctl.config.cia402_settings import Cia402Config
from rtctl.config.models import FrictionParams, PlantConfig
from rtctl.config.rerun_mode import MODES_TEXT, RerunMode, parse_rerun_mode
from rtctl.config.schema import merge, setting
from rtctl.config.sim_settings import SimConfig
from rtctl.errors import ConfigError

ObserverKind = Literal["none", "lugre", "gms"]


@dataclass(frozen=True)
class CanConfig:
    interface: str = "virtual"
    channel: str = "rtctl-sim"
    bitrate: int = setting(1_000_000, ge=10_000, le=1_000_000, unit="bit/s")
    # How long the driver waits, after SYNC, for matching feedback before it calls it lost.
    feedback_timeout_s: float = setting(0.0005, gt=0.0, le=1.0, unit="s")
    # The share of the bitrate the cycle's frames may take with worst-case bit stuffing; a
    # rate beyond it is refused before anything moves.
    max_bus_load: float = setting(1.0, gt=0.0, le=1.0)


@dataclass(frozen=True)
class EstimatorConfig:
    # The estimator's bandwidth; null: derived from counts_per_rev, the rate and the estimator
    # (rtctl.core.estimators.default_bandwidth).
    bandwidth_hz: float | None = None
    # model: the disturbance state's pole, as a share of the bandwidth (a slower disturbance
    # estimate averages more counts; the model carries the fast part).
    disturbance_ratio: float = setting(0.1, gt=0.0, le=10.0)

    def validate(self, path: str) -> None:
        if self.bandwidth_hz is not None and not self.bandwidth_hz > 0.0:
            raise ConfigError(f"{path}.bandwidth_hz", "a number > 0 Hz or null", self.bandwidth_hz)


VelocitySource = Literal["device", "difference", "position", "pll", "model"]


@dataclass(frozen=True)
class EncoderConfig:
    counts_per_rev: int = setting(1 << 20, ge=4, le=1 << 22)
    # "device": the velocity the drive reports; "difference" (alias "position"): counts
    # differenced over the drive's sample interval; "pll": a tracking loop; "model": an
    # observer on the plant model (`plant`) fed the command and the friction estimate.
    velocity_source: VelocitySource = "device"
    estimator: EstimatorConfig = setting(EstimatorConfig())


@dataclass(frozen=True)
class ControllerConfig:
    # "pi", or a user's class as "package.module:ClassName" (see rtctl.core.controllers)
    kind: str = "pi"
    kp: float = setting(4.0, ge=0.0)  # the built-in PI's gains
    ki: float = setting(16.0, ge=0.0)
    output_limit: float = setting(10.0, gt=0.0)  # on the total command, in command units
    params: dict[str, Any] = setting({})  # handed as it is to a user's class

    def validate(self, path: str) -> None:
        if self.kind != "pi" and ":" not in self.kind:
            raise ConfigError(f"{path}.kind", "pi or 'package.module:ClassName'", self.kind)
        if self.kind == "pi" and self.params:
            raise ConfigError(
                f"{path}.params",
                "nothing for kind pi (its gains are controller.kp and controller.ki)",
                self.params,
            )


@dataclass(frozen=True)
class ObserverConfig:
    kind: ObserverKind = "lugre"
    # k, injection of the velocity error; null: 0.25, lowered for a slow velocity estimate
    # (rtctl.core.observers.injection_gain)
    gain: float | None = None
    model: FrictionParams = setting(FrictionParams())

    def validate(self, path: str) -> None:
        if self.gain is not None and not self.gain >= 0.0:
            raise ConfigError(f"{path}.gain", "a number >= 0 or null", self.gain)


@dataclass(frozen=True)
class ReferenceConfig:
    kind: Literal["filtered-noise", "constant", "sine", "steps", "levels"] = "filtered-noise"
    seed: int = setting(1, ge=0)
    value: float = setting(0.0, unit="rad/s")  # constant level; offset of sine and steps
    amplitude: float = setting(0.05, ge=0.0, unit="rad/s")  # sine and steps
    frequency_hz: float = setting(0.1, gt=0.0, unit="Hz")  # sine
    period_s: float = setting(10.0, gt=0.0, unit="s")  # steps: time between level changes
    # levels: each velocity held for its dwell, in order (an identification staircase)
    levels: tuple[float, ...] = ()
    dwell_s: tuple[float, ...] = ()

    def validate(self, path: str) -> None:
        if self.kind != "levels":
            return
        if not self.levels or len(self.dwell_s) != len(self.levels):
            raise ConfigError(
                f"{path}.dwell_s",
                f"one dwell per level ({len(self.levels)} levels, at least one)",
                list(self.dwell_s),
            )
        if any(d <= 0.0 for d in self.dwell_s):
            raise ConfigError(f"{path}.dwell_s", "dwells > 0 s", list(self.dwell_s))


@dataclass(frozen=True)
class RealtimeConfig:
    """Operating-system settings for the real-time clock; all off unless set. Each is reported
    at start; one the process lacks the privilege for is reported and skipped."""

    sched_fifo_priority: int = setting(0, ge=0, le=99)  # 0: the normal scheduler
    cpus: tuple[int, ...] | None = None  # CPU affinity of the loop's process
    mlockall: bool = False  # lock all pages in memory (no page faults mid-run)
    gc: Literal["normal", "freeze", "disable"] = "normal"  # the garbage collector in the run
    spin_s: float = setting(0.0, ge=0.0, le=0.01, unit="s")  # busy-wait before each deadline
    # Python's GIL switch interval while running (None: leave it). The simulated rig device is
    # a thread of this process in real time; a long interval delays its answers.
    switch_interval_s: float | None = None
    # Consecutive missed deadlines before a safe stop; 0: never stop for overruns.
    max_consecutive_overruns: int = setting(0, ge=0)
    # The loop thread's timer slack: how late the kernel may wake a normal (not SCHED_FIFO)
    # thread to batch its wake-ups with others'. Linux gives every thread 50 µs; 1 ns asks for
    # none, and needs no privilege. null: leave the kernel's.
    timer_slack_ns: int | None = setting(1, ge=1, le=10_000_000)


@dataclass(frozen=True)
class SafetyConfig:
    """What the controller watches, and where it stops safely (command zero, amplifier
    disabled, the reason logged)."""

    # Consecutive cycles without valid matched feedback before a safe stop.
    max_lost_feedback: int = setting(10, ge=0, le=100000)
    # No heartbeat from the servo for this long: a safe stop.
    heartbeat_timeout_s: float = setting(0.5, gt=0.0, unit="s")
    # The amplifier must report enabled this soon after the loop asks.
    enable_timeout_s: float = setting(0.5, gt=0.0, unit="s")
    # |measured velocity| beyond this is a fault stop.
    max_velocity: float = setting(50.0, gt=0.0, unit="rad/s")
    # Command slew limit; 0 leaves the slew free.
    slew_limit: float = setting(0.0, ge=0.0, unit="command/s")
    # Allowed position window [min, max] in rad; null: no window.
    position_window: tuple[float, ...] | None = None
    # A position step this much larger than the reported velocity explains is an encoder
    # jump: a fault stop.
    max_position_step: float = setting(0.05, gt=0.0, unit="rad")
    # Position unchanged this many cycles while the reported velocity says it moves: the
    # encoder is frozen, a fault stop.
    frozen_encoder_cycles: int = setting(100, ge=2)
    # Ask the amplifier to clear a fault it reports at start-up (never during a run).
    reset_fault_at_start: bool = False
    # What a drive reports beside its state (CiA 402's statusword): a safe stop when it cannot
    # follow its target; its own limits acting are an event unless asked to stop on them.
    stop_on_following_error: bool = True
    stop_on_internal_limit: bool = False

    def validate(self, path: str) -> None:
        window = self.position_window
        if window is not None and (len(window) != 2 or not window[0] < window[1]):
            raise ConfigError(f"{path}.position_window", "[min, max] with min < max", list(window))


@dataclass(frozen=True)
class CheckConfig:
    """Bounds of `rtctl check`'s motion: it moves the rig a little, and no more."""

    observe_s: float = setting(1.0, gt=0.0, le=60.0, unit="s")  # listening: heartbeat, SYNC
    command: float = setting(1.0, gt=0.0)  # the direction check's command, command units
    duration_s: float = setting(0.5, gt=0.0, le=10.0, unit="s")
    max_velocity: float = setting(2.0, gt=0.0, unit="rad/s")  # the motion stops beyond it
    max_travel: float = setting(0.5, gt=0.0, unit="rad")  # ... or this far from the start
    min_counts: int = setting(8, ge=1)  # the encoder must move at least this far
    # The drive's command watchdog must fault it this soon after the last command.
    watchdog_timeout_s: float = setting(0.05, gt=0.0, le=10.0, unit="s")


@dataclass(frozen=True)
class IdentifyConfig:
    """`rtctl identify`'s experiments; their limits are the safety section's."""

    v_min: float = setting(0.002, gt=0.0, unit="rad/s")  # the staircase's lowest level
    # ... and its highest: the fast levels' spread is what pins σ2 (at 1 rad/s a σ2 of 0.005
    # is 1–3 % of the force, and a coarse encoder's command noise blurred it past ±3 %)
    v_max: float = setting(2.0, gt=0.0, unit="rad/s")
    levels: int = setting(11, ge=4, le=40)  # per direction, log-spaced (a factor ~2 apart)
    settle_s: float = setting(1.5, ge=0.0, unit="s")  # at each level before averaging
    min_dwell_s: float = setting(2.0, gt=0.0, unit="s")  # averaging, at least ...
    # ... and the fastest levels (those that draw the Coulomb + viscous line) at least this:
    # their mean commands' noise is σ2's, and averaging every level this long made the
    # validation 6 minutes longer for little more
    fast_dwell_s: float = setting(6.0, gt=0.0, unit="s")
    counts_per_level: int = setting(40, ge=4)  # ... and until this many counts went by
    # ... but no longer than this: a coarse encoder's slowest levels would take minutes to
    # pass counts_per_level counts, and they are not resolved on counts anyway (the breakaway
    # ramps pin Fs and vs down there)
    max_dwell_s: float = setting(40.0, gt=0.0, unit="s")
    kp: float = setting(20.0, gt=0.0)  # the staircase's PI: stiff, to hold the low levels
    ki: float = setting(400.0, ge=0.0)
    ramp_rate: float = setting(0.02, gt=0.0, unit="command/s")  # breakaway ramps
    # ... and a second ramp each way at this rate, fitted jointly with the first (0: none).
    # Each ramp alone leaves a stiff contact's vs loose (it trades against Fs, σ0 and where
    # the load started in its first count); two rates trade them differently.
    fast_ramp_rate: float = setting(0.08, ge=0.0, unit="command/s")
    # ... stopped this fast: far enough past vs (0.004-0.04) that the edges the fit uses are
    # the load sliding under the ramp, down the Stribeck curve. At 0.05 a 4 096-count ramp
    # moved 12-16 counts in all and its faster twin 7-11, half of them coasting after the
    # stop; at 0.2 both slide their fitted 12 counts under the command (seed 2055).
    ramp_stop_velocity: float = setting(0.2, gt=0.0, unit="rad/s")
    breakaway_counts: int = setting(1, ge=1)  # moved this far from rest: broken away ...
    breakaway_travel: float = setting(0.001, gt=0.0, unit="rad")  # ... and at least this
    sine_share: float = setting(0.5, gt=0.0, lt=1.0)  # presliding: amplitude / Fc
    sine_frequency_hz: float = setting(1.0, gt=0.0, unit="Hz")
    sine_duration_s: float = setting(8.0, gt=0.0, unit="s")
    # GMS: a velocity sine about vs, sliding one way (rtctl.offline.identify_slide), for the
    # elements' attraction; run where each period moves slide_counts counts or more (at
    # 4 096 counts a period at the fastest centre, 0.04 rad/s, moves 26: it does not run)
    slide_frequency_hz: float = setting(1.0, gt=0.0, unit="Hz")
    slide_periods: int = setting(5, ge=2)  # ... after one to settle
    slide_counts: int = setting(40, ge=1)
    max_total_s: float = setting(600.0, gt=0.0, unit="s")  # refuse a longer plan
    # The observer check (rtctl.app.identify_sensitivity): the run, on the rig as identified,
    # with each value at its 95 % interval's ends, on this many reference seeds (0: none)
    observer_seeds: int = setting(2, ge=0)


@dataclass(frozen=True)
class LogConfig:
    out: str | None = None  # MCAP path; None: runs/rtctl-<time>.mcap under the working folder
    can_frames: bool = True
    ring_seconds: float = setting(4.0, gt=0.0, le=600.0, unit="s")  # recorder buffer depth
    # The recorder process's niceness: behind the loop when they share a core (its rings hold
    # ring_seconds, so it catches up later); 0 keeps it at the loop's own.
    recorder_nice: int = setting(10, ge=0, le=19)
    # Live view: off | spawn | connect[:URL] | save:PATH.rrd | serve[:PORT] (streamed by the
    # recorder process; serve binds 127.0.0.1 only)
    rerun: str = "off"

    @property
    def rerun_mode(self) -> RerunMode:
        return parse_rerun_mode(self.rerun)

    def validate(self, path: str) -> None:
        try:
            parse_rerun_mode(self.rerun)
        except ValueError:
            raise ConfigError(
                f"{path}.rerun" if path else "rerun", MODES_TEXT, self.rerun
            ) from None


@dataclass(frozen=True)
class ScheduledChange:
    """Changes the loop applies at the first cycle at or after `t`, as `rtctl tune` would."""

    t: float = setting(0.0, ge=0.0, unit="s")
    set: dict[str, Any] = setting({})  # dotted keys tunable online to their new values


@dataclass(frozen=True)
class RunConfig:
    duration_s: float = setting(60.0, gt=0.0, unit="s")
    rate_hz: float = setting(1000.0, ge=10.0, le=10000.0, unit="Hz")
    clock: Literal["lockstep", "realtime"] = "lockstep"
    backend: Literal["sim", "can", "direct"] = "sim"
    # What the drive speaks: testbed (config/testbed.dbc, this project's own) or cia402 (a
    # CiA 402 drive over CANopen: cia402:).
    protocol: Literal["testbed", "cia402"] = "testbed"
    cia402: Cia402Config = setting(Cia402Config())
    # The plant as the controller knows it: what the model estimator, the observer's
    # injection budget and `rtctl identify` assume (on a rig, its data sheet's values).
    plant: PlantConfig = setting(PlantConfig())
    reference: ReferenceConfig = setting(ReferenceConfig())
    controller: ControllerConfig = setting(ControllerConfig())
    observer: ObserverConfig = setting(ObserverConfig())
    can: CanConfig = setting(CanConfig())
    encoder: EncoderConfig = setting(EncoderConfig())
    sim: SimConfig = setting(SimConfig())
    safety: SafetyConfig = setting(SafetyConfig())
    realtime: RealtimeConfig = setting(RealtimeConfig())
    log: LogConfig = setting(LogConfig())
    check: CheckConfig = setting(CheckConfig())
    identify: IdentifyConfig = setting(IdentifyConfig())
    # Changes at given times in the run (an A/B comparison on the same reference noise).
    schedule: tuple[ScheduledChange, ...] = ()

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz

    @property
    def simulated_plant(self) -> PlantConfig:
        """The plant the simulated rig integrates: sim.plant, or the model where it is null."""
        return self.sim.plant if self.sim.plant is not None else self.plant

    @staticmethod
    def prepare_raw(raw: Mapping[str, Any]) -> Mapping[str, Any]:
        """A `sim.plant` mapping is the true plant read over the model (`plant`), key by key:
        it names what differs. Anything that is not a mapping is left for the schema to
        refuse with its own error."""
        sim = raw.get("sim")
        if not isinstance(sim, Mapping) or not isinstance(sim.get("plant"), Mapping):
            return raw
        model = raw.get("plant")
        if model is not None and not isinstance(model, Mapping):
            return raw
        return {**raw, "sim": {**sim, "plant": merge(model or {}, sim["plant"])}}

    @property
    def cycles(self) -> int:
        return max(1, round(self.duration_s * self.rate_hz))

    def validate(self, path: str) -> None:
        """Cross-section rules; the schedule's sets are planned by rtctl.config.loading, which
        builds every config a run starts from (planning builds RunConfigs itself)."""
        if self.can.interface == "lockstep" and self.clock != "lockstep":
            raise ConfigError(
                "can.interface",
                "an interface that works across threads with clock: realtime (e.g. virtual)",
                self.can.interface,
            )
        for i, entry in enumerate(self.schedule):
            if entry.t >= self.duration_s:
                raise ConfigError(
                    f"schedule[{i}].t", f"a time within the run (< {self.duration_s:g} s)", entry.t
                )
