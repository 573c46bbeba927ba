"""The closed form of a stuck GMS contact against the plant it replaces, and where it
declines to be one."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rtctl.config.models import FrictionParams, GmsParams
from rtctl.core.plant import Plant
from rtctl.core.plant_model import PlantParameters
from rtctl.friction.models import GmsFriction
from rtctl.offline.gms_stuck import stuck_approach, stuck_trajectory

FC, FS, SIGMA2, PERIOD = 0.3, 0.36, 0.012, 1e-3


def _stepped(
    plant: PlantParameters, gms: GmsParams, commands: np.ndarray, substeps: int
) -> tuple[Plant, GmsFriction]:
    elements = GmsFriction(FrictionParams(fs=FS, fc=FC, vs=0.01, sigma2=SIGMA2, gms=gms))
    sim = Plant(plant, elements)
    sim.positions(commands.tolist(), PERIOD, substeps, commands.size + 1, math.inf)
    return sim, elements


@pytest.mark.parametrize("seed", range(6))
def test_the_closed_form_lands_where_the_plant_does(seed: int) -> None:
    rng = np.random.default_rng(seed)
    plant = PlantParameters(
        inertia=float(rng.uniform(1e-3, 1e-2)),
        input_gain=float(rng.uniform(0.5, 2.0)),
        damping=float(rng.uniform(0.0, 0.05)),
    )
    fractions = tuple(float(f) for f in rng.dirichlet(np.full(4, 20.0)))
    gms = GmsParams(
        stiffness=float(10.0 ** rng.uniform(1.0, 2.5)),
        damping=float(rng.uniform(0.0, 0.003)),
        fractions=fractions,
    )
    substeps = int(rng.integers(1, 4))
    # a ramp to 0.85·Fc of the elements' weakest share's limit, held, as a breakaway's climb
    top = 0.85 * FC * min(fractions) * gms.elements / plant.input_gain
    commands = np.concatenate([np.linspace(0.0, top, 4000), np.full(500, top)])
    sim, elements = _stepped(plant, gms, commands, substeps)
    assert not any(elements.slipping)
    stuck = stuck_approach(plant, gms, SIGMA2, FC, commands, PERIOD, substeps)
    assert stuck is not None
    assert stuck.z == pytest.approx(elements.z[0], rel=1e-9)
    assert stuck.velocity == pytest.approx(sim.velocity, rel=1e-6, abs=1e-12)
    assert stuck.position == pytest.approx(sim.position, rel=1e-9)
    assert stuck.friction_force == pytest.approx(sim.friction_force, rel=1e-9)


def test_a_held_command_settles_on_the_springs() -> None:
    """Held long enough, the load stops where the elements' springs carry the command:
    k·N·z = b·u."""
    plant = PlantParameters(inertia=0.004, input_gain=1.5, damping=0.02)
    gms = GmsParams(stiffness=40.0, damping=0.002)
    u = 0.05  # a step: the springs ring to twice it, below Fc
    stuck = stuck_approach(plant, gms, SIGMA2, FC, np.full(20_000, u), PERIOD, 2)
    assert stuck is not None
    assert stuck.z == pytest.approx(plant.input_gain * u / (gms.stiffness * 4), rel=1e-9)
    assert abs(stuck.velocity) < 1e-9
    assert stuck.friction_force == pytest.approx(plant.input_gain * u, rel=1e-9)


def test_no_closed_form_where_an_element_could_slip() -> None:
    plant = PlantParameters(inertia=0.004, input_gain=1.0, damping=0.0)
    gms = GmsParams(stiffness=40.0, damping=0.0015)
    # a step to 0.8·Fc rings the undamped springs to about 1.6·Fc: the elements slip
    commands = np.full(300, 0.8 * FC)
    elements = GmsFriction(FrictionParams(fs=FS, fc=FC, vs=0.01, sigma2=SIGMA2, gms=gms))
    sim, slipped = Plant(plant, elements), False
    for u in commands:  # an element that slips sticks again when the load turns back
        sim.advance(float(u), PERIOD, 2)
        slipped = slipped or any(elements.slipping)
    assert slipped
    assert stuck_approach(plant, gms, SIGMA2, FC, commands, PERIOD, 2) is None
    # no commands: the load at rest, the elements unloaded
    rest = stuck_approach(plant, gms, SIGMA2, FC, np.zeros(0), PERIOD, 2)
    assert rest is not None and (rest.position, rest.velocity, rest.z) == (0.0, 0.0, 0.0)


def test_the_trajectory_holds_stuck_up_to_the_cycle_a_limit_could_be_reached() -> None:
    """On a slow ramp past Fs, `stuck_for` of the elements' least limit counts the cycles
    the plant's elements stay stuck through, its state there is the plant's, and the plant
    slips soon after (the bound is not loose)."""
    plant = PlantParameters(inertia=0.63, input_gain=1.0, damping=0.0)
    gms = GmsParams(stiffness=30.0, damping=0.0015)
    commands = np.linspace(0.0, 1.2 * FS, 6000)
    path = stuck_trajectory(plant, gms, SIGMA2, commands, PERIOD, 2)
    assert path is not None
    # Fs ≥ Fc: the least limit at the speeds the stuck load reaches is g there, below Fs
    probe = GmsFriction(FrictionParams(fs=FS, fc=FC, vs=0.01, sigma2=SIGMA2, gms=gms))
    least = min(gms.alphas()) * probe.g(2.0 * path.speed) / gms.stiffness
    n = path.stuck_for(least)
    assert 0 < n < commands.size
    sim, elements = _stepped(plant, gms, commands[:n], 2)
    assert not any(elements.slipping)
    held = path.state(n)
    assert held.z == pytest.approx(elements.z[0], rel=1e-9)
    assert held.position == pytest.approx(sim.position, rel=1e-9)
    assert held.velocity == pytest.approx(sim.velocity, rel=1e-6, abs=1e-12)
    slipped_after = 0
    while not any(elements.slipping):
        sim.advance(float(commands[n + slipped_after]), PERIOD, 2)
        slipped_after += 1
    assert slipped_after < 0.02 * commands.size  # 70 cycles here, of 6 000
