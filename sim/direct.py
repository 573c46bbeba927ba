"""The `direct` backend: the loop against the plant with no bus in between.

It exists as the floor for benchmarks (how fast is the loop without CAN?) and is not a
simulation of the rig: there is no protocol, no amplifier lifecycle and no faults. A run
through the real protocol uses the `sim` backend.
"""

from __future__ import annotations

from collections.abc import Callable

from rtctl.config.hardware import SimulationSettings
from rtctl.core.hal import Backend, BackendSinks, DriveState, HardwareBase, RowSink, Status
from rtctl.core.plant import Plant
from sim.device import make_plant


class DirectPlantHardware(HardwareBase):
    """Always enabled (no drive in front of the plant); the lifecycle guards are the base's."""

    def __init__(
        self,
        plant: Plant,
        period_s: float,
        substeps: int,
        limit: float,
        now: Callable[[], float],
        plant_sink: RowSink | None,
    ) -> None:
        super().__init__()
        self.plant = plant
        self.period = period_s
        self.substeps = substeps
        self.limit = limit
        self.now = now
        self.plant_sink = plant_sink
        self.measurement.drive_state = DriveState.ENABLED
        self._command = 0.0
        self._started = False

    def _deactivate(self) -> None:
        self._command = 0.0

    def _read(self) -> Status:
        plant = self.plant
        if self._started:
            plant.advance(self._command, self.period, self.substeps)
        self._started = True
        t = self.now()
        if self.plant_sink is not None:
            self.plant_sink.push(
                t, plant.velocity, plant.friction_force, self._command, plant.position
            )
        m = self.measurement
        m.velocity = plant.velocity
        m.position = plant.position
        m.heartbeat_t = t
        self.counters.feedback += 1
        return Status.OK

    def _write(self, command: float) -> Status:
        self._command = max(-self.limit, min(self.limit, command))
        self.counters.commands += 1
        return Status.OK


def open_direct_backend(
    settings: SimulationSettings, now: Callable[[], float], sinks: BackendSinks
) -> Backend:
    plant = make_plant(settings)
    sim = settings.sim
    hw = DirectPlantHardware(
        plant, settings.period_s, sim.substeps, sim.amplifier.limit, now, sinks.plant
    )
    return Backend(hardware=hw, extras={"plant": plant}, true_velocity=lambda: plant.velocity)
