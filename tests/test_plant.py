"""Plants against the closed-form responses of their linear cases."""

from __future__ import annotations

import math

import pytest

from rtctl.config import PlantConfig, Srv02Params
from rtctl.core.plant import Plant
from rtctl.core.plant_model import plant_parameters
from rtctl.friction.models import NoFriction


def test_srv02_parameters_match_the_paper_notes() -> None:
    p = plant_parameters(PlantConfig(kind="srv02"))
    assert p.inertia == pytest.approx(1.9229e-3, rel=1e-4)
    assert p.damping == pytest.approx(0.11087, rel=1e-4)
    assert p.input_gain == pytest.approx(0.2065, rel=1e-3)
    assert p.inertia / p.damping == pytest.approx(0.01734, rel=1e-3)


def test_srv02_on_a_current_amplifier_takes_torque_with_no_back_emf() -> None:
    """A CiA 402 drive in CST closes the current loop: the command is the load's torque and
    the back-EMF no longer damps the motor; the inertia is the same servo's."""
    voltage = plant_parameters(PlantConfig(kind="srv02"))
    current = plant_parameters(PlantConfig(kind="srv02", srv02=Srv02Params(amplifier="current")))
    assert current.inertia == voltage.inertia
    assert (current.input_gain, current.damping) == (1.0, 0.0)
    plant = Plant(current, NoFriction())
    plant.reset(0.0)
    for _ in range(100):
        plant.advance(0.01, 1e-3, 10)
    assert plant.velocity == pytest.approx(0.01 * 0.1 / current.inertia, rel=1e-12)


def test_paper_plant_integrates_torque_exactly() -> None:
    plant = Plant(plant_parameters(PlantConfig(inertia=0.63)), NoFriction())
    plant.reset(0.1)
    for _ in range(500):
        plant.advance(0.5, 1e-3, 10)
    assert plant.velocity == pytest.approx(0.1 + 0.5 * 0.5 / 0.63, rel=1e-12)
    # trapezoidal position under constant acceleration is exact too
    assert plant.position == pytest.approx(0.1 * 0.5 + 0.5 * (0.5 / 0.63) * 0.25, rel=1e-9)


def test_srv02_step_response_is_first_order_with_its_time_constant() -> None:
    params = plant_parameters(PlantConfig(kind="srv02", srv02=Srv02Params()))
    plant = Plant(params, NoFriction())
    plant.reset(0.0)
    tau = params.inertia / params.damping
    final = params.input_gain * 6.0 / params.damping
    worst = 0.0
    for k in range(1, 101):
        plant.advance(6.0, 1e-3, 20)
        exact = final * (1.0 - math.exp(-k * 1e-3 / tau))
        worst = max(worst, abs(plant.velocity - exact) / final)
    assert worst < 2e-3  # implicit Euler at h = 50 µs against a 17 ms time constant
    assert final == pytest.approx(0.2065 * 6 / 0.11087, rel=1e-3)


def test_zero_duration_changes_nothing() -> None:
    plant = Plant(plant_parameters(PlantConfig()), NoFriction())
    plant.reset(0.3)
    plant.advance(1.0, 0.0, 10)
    assert plant.velocity == 0.3 and plant.position == 0.0


def test_positions_are_advance_cycle_by_cycle_up_to_the_first_past_the_stop() -> None:
    """Under a ramp of held commands (the last held beyond them): the same positions as
    advancing cycle by cycle, bit for bit, ending with the first sample past stop_at; where
    none passes it, `cycles` samples."""
    params = plant_parameters(PlantConfig(inertia=0.63))
    commands = [0.001 * k for k in range(300)]
    by_cycle = Plant(params, NoFriction())
    expected = [by_cycle.position]
    for k in range(1, 400):
        by_cycle.advance(commands[min(k - 1, len(commands) - 1)], 1e-3, 10)
        expected.append(by_cycle.position)
    stop = expected[250]
    assert Plant(params, NoFriction()).positions(commands, 1e-3, 10, 400, stop) == expected[:252]
    assert Plant(params, NoFriction()).positions(commands, 1e-3, 10, 400, math.inf) == expected
