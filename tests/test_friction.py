"""Friction models against their closed forms and the invariants any correct one has."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rtctl.config import FrictionConfig, FrictionParams, PlantConfig
from rtctl.core.plant import Plant
from rtctl.core.plant_model import plant_parameters
from rtctl.friction.models import (
    DriftingFriction,
    EqualGmsFriction,
    GmsFriction,
    LuGreFriction,
    StaticFriction,
    make_friction,
    relax,
)

P = FrictionParams()


def stribeck(v: float, fs: float, fc: float, vs: float, exponent: float = 2.0) -> float:
    """The closed form: g(v) = Fc + (Fs − Fc)·exp(−|v/vs|^δ)."""
    return fc + (fs - fc) * math.exp(-(abs(v / vs) ** exponent))


def steady(v: float) -> float:
    return math.copysign(stribeck(v, P.fs, P.fc, P.vs), v) + P.sigma2 * v


def test_stribeck_curve_ends() -> None:
    g = LuGreFriction(P).g
    assert g(0.0) == pytest.approx(P.fs)
    assert g(1.0) == pytest.approx(P.fc)
    assert g(P.vs) == pytest.approx(P.fc + (P.fs - P.fc) / math.e)
    assert g(-P.vs) == g(P.vs)


ASYMMETRIC = FrictionParams(fs_negative=0.25, fc_negative=0.2, stribeck_exponent=0.8)


@pytest.mark.parametrize("model", [LuGreFriction, GmsFriction, StaticFriction])
def test_each_direction_and_the_curve_s_shape_are_the_config_s(model: type) -> None:
    g = model(ASYMMETRIC).g
    p = ASYMMETRIC
    for v in (0.3 * p.vs, p.vs, 4.0 * p.vs):
        assert g(v) == pytest.approx(stribeck(v, p.fs, p.fc, p.vs, 0.8), rel=1e-12)
        assert g(-v) == pytest.approx(stribeck(v, 0.25, 0.2, p.vs, 0.8), rel=1e-12)
    # δ = 0.8 keeps more of Fs − Fc at 2·vs than the paper's δ = 2: exp(−1.74) against exp(−4)
    assert g(2 * p.vs) - p.fc > 5.0 * (LuGreFriction(P).g(2 * p.vs) - p.fc)


@pytest.mark.parametrize("kind", ["lugre", "gms", "stribeck"])
def test_a_steady_slide_has_each_direction_s_friction(kind: str) -> None:
    """Held at a constant velocity long enough, every model settles on sgn(v)·g(v) + σ2·v
    with that direction's levels."""
    p = FrictionConfig(kind=kind, fs_negative=0.25, fc_negative=0.2, stribeck_exponent=1.5)
    for v, (fs, fc) in ((0.02, (p.fs, p.fc)), (-0.02, (0.25, 0.2))):
        model = make_friction(p)
        model.reset(0.0)
        for _ in range(20000):  # driven hard enough that the static model keeps sliding
            f = model.step(v, 1e-4, math.copysign(10.0, v))
        expected = math.copysign(stribeck(v, fs, fc, p.vs, 1.5), v) + p.sigma2 * v
        assert f == pytest.approx(expected, rel=1e-6)


def test_the_static_model_breaks_away_at_each_direction_s_fs() -> None:
    model = StaticFriction(ASYMMETRIC)
    assert model.step(0.0, 1e-3, 0.3) == 0.3  # under Fs+ = 0.33: held
    assert model.step(0.0, 1e-3, -0.3) == -0.25  # beyond Fs− = 0.25: breaks away at it
    assert model.step(0.0, 1e-3, -0.24) == -0.24


def test_a_drift_moves_the_levels_toward_their_share_with_its_time_constant() -> None:
    """Sliding at a constant speed far past vs (g = Fc): the friction follows
    Fc·(1 + share·(1 − e^(−t/τ))) + σ2·v (the bristles undamped: σ1·ż would add the slow
    drift's rate)."""
    p = FrictionConfig(kind="lugre", sigma1=0.0, drift_share=-0.2, drift_time_s=2.0)
    model = make_friction(p)
    assert isinstance(model, DriftingFriction)
    v, h = 1.0, 1e-3
    model.reset(v)
    for k in range(1, 4001):
        f = model.step(v, h, 0.0)
        if k in (2000, 4000):
            level = 1.0 - 0.2 * (1.0 - math.exp(-k * h / 2.0))
            assert f == pytest.approx(level * p.fc + p.sigma2 * v, rel=1e-5)
    assert not isinstance(make_friction(FrictionConfig(kind="lugre")), DriftingFriction)


@given(z=st.floats(-1, 1), a=st.floats(-10, 10), b=st.floats(0.01, 100), h=st.floats(1e-5, 1))
def test_relax_is_the_exact_solution(z: float, a: float, b: float, h: float) -> None:
    expected = a / b + (z - a / b) * math.exp(-b * h)
    assert relax(z, a, b, h) == pytest.approx(expected, rel=1e-9, abs=1e-12)


def test_relax_composes_over_split_steps() -> None:
    # Exact: two half steps equal one whole step.
    once = relax(0.1, 2.0, 3.0, 0.2)
    twice = relax(relax(0.1, 2.0, 3.0, 0.1), 2.0, 3.0, 0.1)
    assert once == pytest.approx(twice, rel=1e-12)


@pytest.mark.parametrize("model_cls", [LuGreFriction, GmsFriction])
@pytest.mark.parametrize("v", [0.5, -0.5, 0.003, -0.003, 0.02, -0.02, 2.0])
def test_steady_state_force_at_constant_velocity(model_cls: type, v: float) -> None:
    model = model_cls(P)
    model.reset(0.0)
    force = 0.0
    for _ in range(20000):  # 20 s at 1 ms: long past every bristle time constant
        force = model.step(v, 1e-3, 0.0)
    assert force == pytest.approx(steady(v), rel=1e-6)


@pytest.mark.parametrize("model_cls", [LuGreFriction, GmsFriction])
def test_reset_is_the_steady_state(model_cls: type) -> None:
    model = model_cls(P)
    model.reset(0.05)
    assert model.step(0.05, 1e-3, 0.0) == pytest.approx(steady(0.05), rel=1e-9)


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.floats(-5, 5, allow_nan=False), min_size=1, max_size=200),
    st.floats(1e-5, 0.1),
)
def test_lugre_bristle_stays_within_fs_over_sigma0(velocities: list[float], h: float) -> None:
    model = LuGreFriction(P)
    model.z = P.fs / P.sigma0  # the bound itself
    for v in velocities:
        model.step(v, h, 0.0)
        assert abs(model.z) <= P.fs / P.sigma0 * (1 + 1e-12)


def _displace(model: LuGreFriction | GmsFriction, x: float, steps: int = 100) -> float:
    """Move from rest by x in `steps` equal steps; return the final force."""
    h = 1e-3
    v = x / (steps * h)
    force = 0.0
    for _ in range(steps):
        force = model.step(v, h, 0.0)
    # the damping terms scale with v; remove them to leave the spring part
    return force - P.sigma2 * v


def test_lugre_presliding_stiffness_is_sigma0() -> None:
    model = LuGreFriction(P)
    x = 1e-7
    spring = _displace(model, x) - P.sigma1 * x / 0.1
    assert spring / x == pytest.approx(P.sigma0, rel=1e-3)


def test_gms_presliding_stiffness_is_the_sum_of_element_stiffness() -> None:
    model = GmsFriction(P)
    x = 1e-5
    spring = _displace(model, x) - P.gms.elements * P.gms.damping * x / 0.1
    assert spring / x == pytest.approx(P.gms.elements * P.gms.stiffness, rel=1e-6)


def _gms_unequal_params() -> FrictionParams:
    return FrictionParams(
        gms=FrictionParams().gms.__class__(elements=4, fractions=(0.1, 0.2, 0.3, 0.4))
    )


def _gms_unequal() -> GmsFriction:
    # Unequal elements slip one after another: a piecewise-linear virgin curve.
    return GmsFriction(_gms_unequal_params())


def _move(model: GmsFriction, dx: float, steps: int = 200) -> float:
    h = 1e-3
    v = dx / (steps * h)
    force = 0.0
    for _ in range(steps):
        force = model.step(v, h, 0.0)
    return force - P.sigma2 * v


@pytest.mark.parametrize(
    ("elements", "exponent", "attraction"), [(1, 2.0, 0.025), (4, 2.0, 0.003), (7, 0.7, 0.3)]
)
def test_equal_elements_as_one_are_the_elements_to_the_bit(
    elements: int, exponent: float, attraction: float
) -> None:
    """EqualGmsFriction's one element is GmsFriction's N of equal shares: the same plant
    positions to the bit through sticking, slipping each way and reversals, from a reset
    at speed and from elements loaded at rest."""
    gms = P.gms.__class__(elements=elements, stiffness=30.0, attraction=attraction)
    params = FrictionParams(gms=gms, stribeck_exponent=exponent)
    plant = plant_parameters(PlantConfig())
    # swings past breakaway both ways, slowly enough to stick at each turn
    commands = [0.6 * math.sin(2.0 * math.pi * 0.7 * i * 1e-3) + 0.05 for i in range(4000)]
    for start in ("reset", "loaded"):
        runs = []
        for model in (GmsFriction(params), EqualGmsFriction(params)):
            if start == "reset":
                model.reset(0.02)
            else:
                model.load(0.2 / (gms.stiffness * elements))
            runs.append(Plant(plant, model).positions(commands, 1e-3, 2, 4001, math.inf))
        assert runs[0] == runs[1]
        x = np.array(runs[0])
        assert x.max() > 0.1 and (np.maximum.accumulate(x) - x).max() > 0.05  # there and back


def test_equal_elements_refuse_unequal_shares() -> None:
    with pytest.raises(ValueError, match="shares differ"):
        EqualGmsFriction(_gms_unequal_params())


def test_gms_hysteresis_has_nonlocal_memory() -> None:
    """Return-point memory: after an inner loop closes, the force curve continues as if the
    inner loop never happened (the hallmark of Maxwell-slip models)."""
    model = _gms_unequal()
    # Elements slip at deflections α_i·Fs/k = 0.0013, 0.0026, 0.0040, 0.0053 rad (at v≈0),
    # so 3e-3 lies on the virgin curve with two elements slipping.
    a = _move(model, 3e-3)
    b = _move(model, -2e-3)  # reversal: an inner branch
    _move(model, 1e-3)  # partial return
    _move(model, -1e-3)  # inner reversal ...
    back_at_b = _move(model, 0.0, steps=1)
    assert back_at_b == pytest.approx(b, abs=1e-4)
    closed = _move(model, 2e-3)  # ... closing the outer loop back to the first reversal point
    assert closed == pytest.approx(a, abs=1e-4)


def _drift(kind: str) -> float:
    """Position change over 30 s under a force oscillating below breakaway around a bias.

    The force is ramped in over 5 s: GMS's pre-sliding spring with the paper's tiny damping
    is a nearly undamped oscillator, and a step would ring on past the slip limits.
    """
    plant = Plant(plant_parameters(PlantConfig()), make_friction(FrictionConfig(kind=kind)))
    plant.reset(0.0)
    period = 0.001
    marks = {}
    for k in range(40000):
        t = k * period
        ramp = min(1.0, t / 5.0)
        plant.advance(ramp * (0.15 + 0.1 * math.sin(2 * math.pi * 0.2 * t)), period, 4)
        if k in (9999, 39999):
            marks[k] = plant.position
    return marks[39999] - marks[9999]  # whole periods of the 0.2 Hz force: same phase


def test_lugre_drifts_below_breakaway_and_gms_does_not() -> None:
    lugre = _drift("lugre")
    gms = _drift("gms")
    assert lugre > 1e-3  # LuGre creeps forward cycle after cycle
    assert abs(gms) < 2e-5  # GMS stays on its closed loop (what is left is ringing)
    assert lugre > 100 * abs(gms)


def test_static_model_holds_below_fs_and_breaks_away_above() -> None:
    plant = Plant(plant_parameters(PlantConfig()), StaticFriction(P))
    plant.reset(0.0)
    for _ in range(1000):
        plant.advance(0.3, 1e-3, 4)  # below Fs = 0.33
    assert plant.velocity == 0.0 and plant.position == 0.0
    assert plant.friction_force == pytest.approx(0.3)
    for _ in range(1000):
        plant.advance(0.4, 1e-3, 4)
    # Sliding: J·a = 0.4 − (g(v) + σ2·v) > 0; after 1 s the velocity is well above 0.1.
    assert plant.velocity > 0.1
    for _ in range(3000):
        plant.advance(0.0, 1e-3, 4)  # no drive: friction stops it and it stays stopped
    assert plant.velocity == 0.0


def test_make_friction_kinds() -> None:
    kinds = {
        "none": "NoFriction",
        "stribeck": "StaticFriction",
        "lugre": "LuGreFriction",
        "gms": "GmsFriction",
    }
    for kind, name in kinds.items():
        assert type(make_friction(FrictionConfig(kind=kind))).__name__ == name  # type: ignore[arg-type]


@given(
    z=st.floats(-3e-4, 3e-4),
    v=st.floats(-2, 2),
    h=st.floats(1e-5, 1e-2),
    injection=st.floats(-1, 1),
)
def test_lugre_step_is_relax_of_the_bristle_law(
    z: float, v: float, h: float, injection: float
) -> None:
    """The step is written out for speed; it must stay the exact update of
    ż = (v + injection) − σ0·|v|/g(v)·z."""
    model = LuGreFriction(P)
    model.z = z
    force = model.step(v, h, 0.0, injection)
    b = P.sigma0 * abs(v) / stribeck(v, P.fs, P.fc, P.vs)
    z1 = relax(z, v + injection, b, h)
    assert model.z == pytest.approx(z1, rel=1e-12, abs=1e-18)
    expected = P.sigma0 * z1 + P.sigma1 * (z1 - z) / h + P.sigma2 * v
    assert force == pytest.approx(expected, rel=1e-9, abs=1e-12)
