"""The settings sections a backend is opened with: what a driver is told of the rig, and what
the simulated rig is told beyond it. A backend factory takes its own section, as a ros2_control
hardware component gets only its own HardwareInfo; the composition root (rtctl.app.backends)
cuts the sections out of the run's config."""

from __future__ import annotations

from dataclasses import dataclass, field

from rtctl.config.cia402_settings import Cia402Config
from rtctl.config.models import PlantConfig
from rtctl.config.settings import CanConfig, RunConfig
from rtctl.config.sim_settings import SimConfig


@dataclass(frozen=True)
class DriverSettings:
    """A driver's section: its bus, the encoder it reads, and the cycle it runs."""

    can: CanConfig
    counts_per_rev: int  # at the load, what the controller is told
    period_s: float
    protocol: str = "testbed"
    cia402: Cia402Config = field(default_factory=Cia402Config)

    @classmethod
    def of(cls, config: RunConfig) -> DriverSettings:
        return cls(
            config.can,
            config.encoder.counts_per_rev,
            config.period_s,
            config.protocol,
            config.cia402,
        )


@dataclass(frozen=True)
class SimulationSettings:
    """The simulated rig's section: the driver's, the simulation's own, the true plant it
    integrates, whether time is virtual, and the plant's velocity at the start."""

    driver: DriverSettings
    sim: SimConfig
    plant: PlantConfig  # the true plant (RunConfig.simulated_plant)
    lockstep: bool
    initial_velocity: float

    @classmethod
    def of(cls, config: RunConfig, initial_velocity: float) -> SimulationSettings:
        return cls(
            DriverSettings.of(config),
            config.sim,
            config.simulated_plant,
            config.clock == "lockstep",
            initial_velocity,
        )

    @property
    def period_s(self) -> float:
        return self.driver.period_s
