"""The simulated rig's own settings (`sim:`): its amplifier, its encoder, how it is wired,
and the faults it injects. Its true plant and friction are rtctl.config.models'.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from rtctl.config.cia402_settings import SimCia402Config
from rtctl.config.models import FrictionConfig, PlantConfig
from rtctl.config.schema import setting


@dataclass(frozen=True)
class AmplifierConfig:
    limit: float = setting(10.0, gt=0.0)  # saturation, in command units (N·m or V)
    # The amplifier faults (and its output goes to zero) when no valid command arrives for
    # this long while it is enabled: the device side of the watchdog pair.
    command_timeout_s: float = setting(0.05, gt=0.0, le=10.0, unit="s")
    # To compare with a drive of coarser command (CiA 402's per mille of the rated torque):
    # the command rounded to this step (0: as the DBC carries it), and applied from the next
    # SYNC on, as a synchronous drive applies its RPDO, rather than on arrival.
    command_step: float = setting(0.0, ge=0.0)
    apply_at_sync: bool = False


@dataclass(frozen=True)
class FaultsConfig:
    """Faults the simulated rig injects, each off by default, reproducible from `seed`."""

    seed: int = setting(0, ge=0)
    drop_feedback: float = setting(0.0, ge=0.0, le=1.0)  # share of answers not sent
    delay_feedback: float = setting(0.0, ge=0.0, le=1.0)  # share held back one cycle
    duplicate_feedback: float = setting(0.0, ge=0.0, le=1.0)  # share sent twice
    corrupt_feedback: float = setting(0.0, ge=0.0, le=1.0)  # share with a flipped bit
    error_frames: float = setting(0.0, ge=0.0, le=1.0)  # chance per cycle of an error frame
    freeze_encoder_at_s: float | None = None  # the encoder repeats its last reading from then
    encoder_jump_at_s: float | None = None  # the count jumps once by encoder_jump_counts
    encoder_jump_counts: int = setting(100000, ge=-(1 << 22), le=1 << 22)
    amplifier_fault_at_s: float | None = None  # the amplifier reports an overcurrent fault
    silent_at_s: float | None = None  # the device sends nothing at all from then
    silent_for_s: float | None = None  # ... for this long (null: for good): a stall
    # A drive that speaks another protocol version than the DBC's (it says so in every
    # heartbeat); null: the DBC's.
    protocol_version: int | None = setting(None, ge=0, le=255)
    no_heartbeat: bool = False  # the drive never sends its heartbeat
    watchdog_never_trips: bool = False  # the drive's command watchdog is broken


@dataclass(frozen=True)
class WiringConfig:
    """How the simulated rig is wired: a sign of -1 is a motor or an encoder wired the wrong
    way round, the mistake `rtctl check` exists to catch before the first closed loop."""

    encoder_sign: Literal[1, -1] = 1  # the encoder counts down when the load turns positive
    motor_sign: Literal[1, -1] = 1  # a positive command turns the motor negative


@dataclass(frozen=True)
class SimEncoderConfig:
    """The simulated drive's encoder and its own velocity estimate."""

    # Counts per revolution at the load; null: encoder.counts_per_rev (what the controller
    # is told), so a mismatch can be simulated on purpose.
    counts_per_rev: int | None = setting(None, ge=4, le=1 << 22)
    # The velocity the drive reports: "ideal" the plant's true velocity (an idealisation, to
    # the protocol's 1e-5 rad/s); "difference" counts differenced over the drive's sample
    # interval; "tracking" a critically damped tracking loop at the SYNC rate, as drives run.
    velocity: Literal["ideal", "difference", "tracking"] = "ideal"
    tracking_bandwidth_hz: float = setting(50.0, gt=0.0, unit="Hz")
    # The drive latches the encoder this long before it answers a SYNC (0 to 10 periods).
    latency_s: float = setting(0.0, ge=0.0, le=0.01, unit="s")


@dataclass(frozen=True)
class SimConfig:
    # The simulated rig's true plant; null: the model (the top-level `plant`). Given as a
    # mapping, it is read key by key over the model, so `sim.plant.inertia: 0.7` is the model
    # with another inertia (RunConfig.prepare_raw).
    plant: PlantConfig | None = None
    friction: FrictionConfig = setting(FrictionConfig())
    amplifier: AmplifierConfig = setting(AmplifierConfig())
    encoder: SimEncoderConfig = setting(SimEncoderConfig())
    wiring: WiringConfig = setting(WiringConfig())
    substeps: int = setting(10, ge=1, le=1000)  # plant integration steps per control period
    # The bus between driver and simulated rig when can.interface is `virtual`. auto: in
    # lockstep rtctl's one-thread wire (sim/wire.py, same frames at a fraction of the cost),
    # in real time python-can's virtual bus; virtual: python-can's virtual bus always.
    wire: Literal["auto", "virtual"] = "auto"
    faults: FaultsConfig = setting(FaultsConfig())
    cia402: SimCia402Config = setting(SimCia402Config())  # the simulated CiA 402 drive
