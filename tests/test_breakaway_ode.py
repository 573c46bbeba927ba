"""The continuous LuGre contact the breakaway fit simulates, against closed forms and the
plant's own fixed-step scheme run fine."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rtctl.config import FrictionParams
from rtctl.core.plant import Plant
from rtctl.core.plant_model import PlantParameters
from rtctl.friction.models import LuGreFriction
from rtctl.offline import breakaway_ode as ode

PERIOD = 1e-3
PLANT = PlantParameters(inertia=0.63, input_gain=1.0, damping=0.0)


def test_a_stiff_contact_slides_as_coulomb_friction_under_a_constant_command() -> None:
    """Stiff bristles and a tiny vs: LuGre is Coulomb friction, so under a constant command
    above Fs (applied from the first cycle on, the contact unloaded before) the load
    accelerates at (u − Fc)/J from rest: x = ½·a·t², t from the command's step (the line
    through the holds' midpoints puts it at the first cycle's end)."""
    contact = ode.LuGreContact(fs=0.3, fc=0.2, vs=1e-4, sigma0=1e6, sigma1=0.0, sigma2=0.0)
    u = np.full(1001, 0.5)
    u[0] = 0.0
    x = ode.travelled(contact, PLANT, u, PERIOD, 1000, stop_at=math.inf)
    t = np.arange(x.size) * PERIOD - PERIOD
    a = (0.5 - 0.2) / PLANT.inertia
    assert x[-1] == pytest.approx(0.5 * a * t[-1] ** 2, rel=2e-3)
    assert x[500] == pytest.approx(0.5 * a * t[500] ** 2, rel=5e-3)


def test_viscous_sliding_settles_at_the_static_curve_s_velocity() -> None:
    """Far above vs the load settles where u = Fc + σ2·v: v = (u − Fc)/σ2, approached with the
    time constant J/σ2."""
    contact = ode.LuGreContact(fs=0.3, fc=0.2, vs=0.01, sigma0=1000.0, sigma1=10.0, sigma2=0.5)
    u = np.full(20000, 0.35)
    u[0] = 0.0
    x = ode.travelled(contact, PLANT, u, PERIOD, 20000, stop_at=math.inf)
    v_end = (x[-1] - x[-101]) / (100 * PERIOD)
    assert v_end == pytest.approx((0.35 - 0.2) / 0.5, rel=1e-3)


def test_below_coulomb_the_contact_holds_with_its_bristles_deflected() -> None:
    """A command ramped to half of Fc and held: the load only deflects the bristles, by
    Δu/σ0 from where it started (the creep at half Fc is a fraction of that)."""
    contact = ode.LuGreContact(fs=0.3, fc=0.2, vs=0.01, sigma0=2000.0, sigma1=40.0, sigma2=0.01)
    u = np.concatenate([np.linspace(0.0, 0.1, 2000), np.full(2000, 0.1)])
    x = ode.travelled(contact, PLANT, u, PERIOD, u.size, stop_at=math.inf)
    assert x[-1] == pytest.approx(0.1 / 2000.0, rel=0.5)
    assert abs(x[-1] - x[-500]) < 1e-7  # held, not sliding


def test_it_agrees_with_the_plant_s_fixed_step_scheme_run_fine_through_a_breakaway() -> None:
    """A slow ramp through Fs: the adaptive solution and the plant's scheme at 40 sub-steps a
    cycle (converged to within a cycle) cross each position within two cycles of each
    other, and it stops one sample past `stop_at`."""
    params = FrictionParams(fs=0.33, fc=0.28, vs=0.01, sigma0=1000.0, sigma1=20.0, sigma2=0.0176)
    contact = ode.LuGreContact(0.33, 0.28, 0.01, 1000.0, 20.0, 0.0176)
    u = 0.25 + 0.02 * np.arange(6000) * PERIOD
    stop = 0.02
    x = ode.travelled(contact, PLANT, u, PERIOD, u.size, stop_at=stop)
    bristles = LuGreFriction(params)
    bristles.z = u[0] / params.sigma0
    plant = Plant(PLANT, bristles)
    fine = [0.0]
    for k in range(x.size - 1):
        plant.advance(float(u[k]), PERIOD, 40)
        fine.append(plant.position)
    assert x[-1] > stop and x[-2] <= stop  # one sample past, no more
    for level in (0.001, 0.005, 0.01, 0.019):
        ours = int(np.argmax(x >= level))
        theirs = int(np.argmax(np.asarray(fine) >= level))
        assert abs(ours - theirs) <= 2, level


@pytest.mark.parametrize(
    "contact",
    [
        ode.LuGreContact(0.33, 0.28, 0.01, 1000.0, 20.0, 0.0176),
        ode.LuGreContact(0.45, 0.25, 0.004, 4800.0, 150.0, 0.005, exponent=0.6),
        ode.LuGreContact(0.2, 0.18, 0.04, 300.0, 1.5, 0.05, exponent=3.5),
        ode.LuGreContact(0.33, 0.28, 0.01, 3e5, 40.0, 0.0176),  # stiff: LSODA takes over
    ],
)
def test_it_agrees_with_a_converged_solution_of_the_same_dynamics_through_a_breakaway(
    contact: ode.LuGreContact,
) -> None:
    """The explicit pair and its dense output (and, for the stiff contact, LSODA from where
    it took over) against ODEPACK's LSODA (scipy's odeint) on the same right-hand side at a
    thousand times tighter tolerances: every sample within 1e-7 rad (a 4 096-count encoder's
    count on a 70:1 gear is 2.2e-5 rad), the same samples up to one past `stop_at`. A wrong
    coefficient in the tableau or the quartic shows as errors far above that."""
    from scipy.integrate import odeint

    u = 0.9 * contact.fc + 0.02 * np.arange(15000) * PERIOD
    stop = 0.01
    x = ode.travelled(contact, PLANT, u, PERIOD, u.size, stop_at=stop)
    dynamics = ode._Dynamics(contact, PLANT, u.tolist(), PERIOD)
    times = np.arange(u.size + 1) * PERIOD
    y0 = [0.0, 0.0, float(u[0]) / contact.sigma0]
    fine = (1e-13, 1e-13, 1e-16)
    converged = odeint(dynamics.rhs, y0, times, rtol=1e-12, atol=fine, mxstep=100000)[:, 0]
    first_past = int(np.argmax(converged > stop))
    assert first_past > 0  # the ramp broke the contact away
    assert x.size == first_past + 1
    assert np.max(np.abs(x - converged[: x.size])) < 1e-7


def test_a_stiffness_interval_past_a_float_s_range_is_unbounded_without_a_warning() -> None:
    import warnings

    from rtctl.offline.identify_breakaway import _exp10

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert _exp10(3.0) == pytest.approx(1000.0)
        assert _exp10(400.0) == math.inf
        assert _exp10(-400.0) == 0.0


@pytest.mark.parametrize(("sigma0", "zeta"), [(500.0, 0.1), (3000.0, 0.1), (500.0, 0.8)])
def test_a_stretch_cut_from_a_long_ramp_continues_it_from_the_creep(
    sigma0: float, zeta: float
) -> None:
    """A ramp from rest at zero, simulated whole (its start's ringing long decayed), against
    its stretch from 0.9·Fc on simulated from the creep at the ramp's rate: within 1e-6 rad
    of the whole one's travel from there (a 65 536-count encoder's count is 9.6e-5 rad).
    Started at rest instead, the stretch rings by v/ω and misses by several times more."""
    sigma1 = 2.0 * zeta * math.sqrt(sigma0 * PLANT.inertia)
    contact = ode.LuGreContact(0.4, 0.3, 0.01, sigma0, sigma1, 0.01)
    rate = 0.02
    u = rate * np.arange(19000) * PERIOD
    start = 13500  # 0.27, 0.9·Fc
    whole = ode.travelled(contact, PLANT, u, PERIOD, u.size, stop_at=math.inf)
    expected = whole[start:] - whole[start]
    crept = ode.travelled(contact, PLANT, u[start:], PERIOD, expected.size - 1, math.inf, rate)
    rested = ode.travelled(contact, PLANT, u[start:], PERIOD, expected.size - 1, math.inf)
    assert np.max(np.abs(crept - expected)) < 1e-6
    assert np.max(np.abs(rested - expected)) > 10.0 * np.max(np.abs(crept - expected))


def test_the_creep_holds_the_command_and_deflects_at_its_rate() -> None:
    """The creep: the force σ0·z + σ1·ż + σ2·v is the command, the bristles deflect at
    u̇/σ0, and the load's velocity is what LuGre's ż = v − σ0·|v|·z/g (g at rest, Fs) needs
    for that; at no rate, at rest holding u/σ0."""
    contact = ode.LuGreContact(0.4, 0.3, 0.01, 800.0, 12.0, 0.02)
    v, z = ode.creeping(contact, 0.27, 0.05)
    dz = 0.05 / 800.0
    assert 800.0 * z + 12.0 * dz + 0.02 * v == pytest.approx(0.27, rel=1e-12)
    assert v - 800.0 * v * z / 0.4 == pytest.approx(dz, rel=1e-3)
    assert ode.creeping(contact, 0.27, 0.0) == (0.0, pytest.approx(0.27 / 800.0))
