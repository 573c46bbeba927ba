"""The composition root: each backend opened on its own section of the run's config."""

from __future__ import annotations

import dataclasses

import pytest

from rtctl.app.backends import BACKENDS, open_backend
from rtctl.config.hardware import DriverSettings, SimulationSettings
from rtctl.core.hal import BackendSinks, DriveState
from rtctl.errors import HardwareError
from tests.conftest import config, run


def test_a_rig_backend_is_given_the_drivers_section_alone() -> None:
    cfg = config("encoder.counts_per_rev=4096", "rate_hz=500")
    section = BACKENDS["can"].section(cfg, 0.3)
    assert section == DriverSettings(cfg.can, 4096, 0.002)
    assert not hasattr(section, "sim")


def test_a_simulated_backend_gets_the_true_plant_and_its_start() -> None:
    cfg = config("plant.kind=srv02", "sim.plant.srv02.ra=3.0")
    section = BACKENDS["sim"].section(cfg, 0.25)
    assert isinstance(section, SimulationSettings)
    assert section.plant.srv02.ra == 3.0 and cfg.plant.srv02.ra == 2.6
    assert (section.initial_velocity, section.lockstep) == (0.25, True)


@pytest.mark.parametrize("name", ["sim", "direct"])
def test_the_simulated_backends_start_their_plant_where_asked(name: str) -> None:
    backend = open_backend(config(f"backend={name}"), lambda: 0.0, BackendSinks(), 0.125)
    try:
        assert backend.true_velocity is not None and backend.true_velocity() == 0.125
        backend.hardware.configure()
        assert backend.hardware.measurement.drive_state in set(DriveState)
    finally:
        backend.close()


def test_an_unknown_backend_is_a_hardware_error_naming_the_known_ones() -> None:
    cfg = dataclasses.replace(config(), backend="bogus")  # type: ignore[arg-type]
    with pytest.raises(HardwareError, match="no backend named 'bogus'; known: sim, can, direct"):
        open_backend(cfg, lambda: 0.0, BackendSinks())


def test_sinks_forward_events_only_where_one_is_given() -> None:
    seen: list[tuple[float, str, str, str]] = []
    BackendSinks(events=lambda *e: seen.append(e)).event(1.0, "info", "bring-up", "NMT start")
    BackendSinks().event(1.0, "info", "bring-up", "nowhere")
    assert seen == [(1.0, "info", "bring-up", "NMT start")]


def test_direct_backend_matches_the_can_path_closely() -> None:
    """Same plant, no bus: only the protocol's quantisation separates the two."""
    over_can = run(None, "duration_s=5")
    direct = run(None, "duration_s=5", "backend=direct")
    assert direct.stats.stop_reason == "completed"
    assert direct.stats.mse == pytest.approx(over_can.stats.mse, rel=0.02)
