"""Velocity estimators against closed forms: a constant velocity with zero steady-state error,
a ramp's lag as the loop's design says, the noise gain at the bandwidth, stalls, and a start
from the first reading without a spike."""

from __future__ import annotations

import math

import pytest

from rtctl.config import PlantConfig
from rtctl.core.estimators import (
    DifferenceEstimator,
    ModelEstimator,
    PllEstimator,
    VelocityEstimator,
    default_bandwidth,
    loop_bandwidth,
    make_estimator,
)
from rtctl.core.plant_model import plant_parameters

FINE = 1e-9  # rad a count: quantisation out of the way of the closed forms
T = 1e-3
PAPER = plant_parameters(PlantConfig())
SRV02 = plant_parameters(PlantConfig(kind="srv02"))


def drive(
    est: VelocityEstimator,
    position: object,
    seconds: float,
    *,
    h: float = T,
    q: float = FINE,
    command: float = 0.0,
) -> list[float]:
    """Step `est` with the counts of position(t) every h; the estimates."""
    pos = position  # type: ignore[assignment]
    est.reset(round(pos(0.0) / q), 0.0)  # type: ignore[operator]
    out = []
    for k in range(1, round(seconds / h) + 1):
        out.append(est.update(round(pos(k * h) / q), h, command, 0.0))  # type: ignore[operator]
    return out


def estimators(bandwidth: float, q: float = FINE, h: float = T) -> list[VelocityEstimator]:
    return [PllEstimator(q, bandwidth), ModelEstimator(q, bandwidth, PAPER, h)]


@pytest.mark.parametrize("index", [0, 1], ids=["pll", "model"])
def test_a_constant_velocity_is_tracked_with_zero_steady_state_error(index: int) -> None:
    est = estimators(30.0)[index]
    v = drive(est, lambda t: 2.0 * t + 0.3, 2.0)
    assert v[-1] == pytest.approx(2.0, abs=1e-6)


def test_difference_is_exact_for_a_constant_velocity_and_one_count_coarse() -> None:
    q = 2 * math.pi / 4096
    v = drive(DifferenceEstimator(q), lambda t: 0.5 * t, 1.0, q=q)
    assert sum(v) / len(v) == pytest.approx(0.5, rel=1e-2)
    assert {round(x / (q / T)) for x in v} <= {0, 1}  # each sample: zero or one count


def test_the_pll_lags_a_ramp_by_two_accelerations_over_its_bandwidth() -> None:
    omega, a = 20.0, 1.5
    v = drive(PllEstimator(FINE, omega), lambda t: 0.5 * a * t * t, 3.0, h=1e-4)
    lag = a * 3.0 - v[-1]
    assert lag == pytest.approx(2 * a / omega, rel=0.01)  # kp·a/ki with kp = 2ω, ki = ω²


def test_the_model_observer_has_no_lag_on_a_ramp_it_is_told_about() -> None:
    """The command the plant gets, J·a for the paper plant: the model predicts the ramp."""
    a = 1.5
    est = ModelEstimator(FINE, 20.0, PAPER, T)
    v = drive(est, lambda t: 0.5 * a * t * t, 1.0, command=PAPER.inertia * a / PAPER.input_gain)
    assert v[-1] == pytest.approx(a * 1.0, abs=1e-6)
    # An acceleration it is not told about is a constant disturbance: the third state takes
    # it up, and the steady-state lag is zero too.
    est = ModelEstimator(FINE, 20.0, PAPER, T)
    v = drive(est, lambda t: 0.5 * a * t * t, 3.0)
    assert v[-1] == pytest.approx(a * 3.0, abs=1e-5)


def test_the_pll_noise_gain_at_its_bandwidth() -> None:
    """The estimate over the true velocity is ω²/(s + ω)², a critically damped low-pass: at
    s = jω its magnitude is |ω² / (2jω²)| = 1/2, and position noise there is passed to the
    velocity estimate with that gain times ω."""
    omega, amplitude = 10.0, 0.01
    h = 1e-4
    v = drive(PllEstimator(FINE, omega), lambda t: amplitude * math.sin(omega * t), 6.0, h=h)
    steady = v[len(v) // 2 :]
    assert max(abs(x) for x in steady) / (amplitude * omega) == pytest.approx(0.5, rel=0.01)


def test_a_stall_of_several_periods_is_one_interval_not_a_jump() -> None:
    """After a stall the next sample is 9 periods on: difference and model account for it."""
    for est in (
        DifferenceEstimator(FINE),
        ModelEstimator(FINE, 20.0, SRV02, T),
        PllEstimator(FINE, 250.0, T),  # ω·dt = 2.25 over the stall: stepped in periods
    ):
        est.reset(0, 1.0)
        for k in range(1, 200):
            v = est.update(round(k * T / FINE), T, SRV02.damping / SRV02.input_gain, 0.0)
        v = est.update(round((199 + 9) * T / FINE), 9 * T, SRV02.damping / SRV02.input_gain, 0.0)
        assert v == pytest.approx(1.0, abs=1e-3), type(est).__name__


@pytest.mark.parametrize("index", [0, 1], ids=["pll", "model"])
def test_the_estimate_starts_from_the_first_reading(index: int) -> None:
    """No spike: reset with the drive's velocity, and the first update carries on from it."""
    est = estimators(50.0)[index]
    est.reset(1000, 0.7)
    first = est.update(1000 + round(0.7 * T / FINE), T, 0.0, 0.0)
    assert first == pytest.approx(0.7, abs=1e-3)


def test_default_bandwidths_follow_resolution_rate_and_loop() -> None:
    coarse = default_bandwidth("model", 2 * math.pi / 4096, T)
    fine = default_bandwidth("model", 2 * math.pi / 286720, T)
    assert 0 < coarse < fine <= 0.25 / T  # a finer encoder affords a faster estimate
    assert default_bandwidth("model", 2 * math.pi / 4096, T / 2) > coarse  # so does a faster rate
    # never slower than two (model) or three (pll) times the loop it feeds (srv02 at
    # kp = 0.1), nor faster than a quarter of the rate
    rig_loop = loop_bandwidth(SRV02, 0.1)
    assert rig_loop == pytest.approx((SRV02.input_gain * 0.1 + SRV02.damping) / SRV02.inertia)
    model = default_bandwidth("model", 2 * math.pi / 4096, T, rig_loop)
    pll = default_bandwidth("pll", 2 * math.pi / 4096, T, rig_loop)
    assert model == pytest.approx(2 * rig_loop) and pll == pytest.approx(3 * rig_loop)
    assert default_bandwidth("model", 2 * math.pi / 4096, T, 1e6) == pytest.approx(0.25 / T)
    # a tracking loop without a model wants more bandwidth than the model-based observer
    assert default_bandwidth("pll", 2 * math.pi / 4096, T) > coarse


def test_make_estimator_names() -> None:
    q = 2 * math.pi / 4096
    assert make_estimator("device", None, q, T, PAPER) is None
    assert isinstance(make_estimator("position", None, q, T, PAPER), DifferenceEstimator)
    pll = make_estimator("pll", 5.0, q, T, PAPER)
    assert isinstance(pll, PllEstimator) and pll.kp == pytest.approx(2 * 2 * math.pi * 5.0)
    assert isinstance(make_estimator("model", None, q, T, PAPER), ModelEstimator)


def test_the_pll_steps_a_long_interval_in_periods_and_does_not_overshoot() -> None:
    """The velocity ramps from 1.0 to 1.2 rad/s during a 9-period stall. Stepped in periods
    the estimate moves toward it; one 9 ms step at ω = 250 rad/s (ω·dt = 2.25) would jump
    to 1.5 rad/s, a velocity the plant never had."""
    est = PllEstimator(FINE, 250.0, T)
    est.reset(0, 1.0)
    x = 0.0
    for _ in range(199):
        x += 1.0 * T
        est.update(round(x / FINE), T, 0.0, 0.0)
    x += 9 * T * 1.1  # the mean of the ramp over the stall
    assert 1.0 < est.update(round(x / FINE), 9 * T, 0.0, 0.0) < 1.2


def test_the_observer_gain_follows_the_velocity_estimate() -> None:
    """observer.gain null: the paper's 0.25, lowered so the injection loop's natural frequency
    √(k·σ0/J) stays at or below the estimate's bandwidth / 1.5; a gain the config names is
    kept as it is, whatever the estimate."""
    from rtctl.config import ObserverConfig, load_config
    from rtctl.core.observers import (
        INJECTION_MARGIN,
        PAPER_GAIN,
        ModelObserver,
        injection_budget,
        injection_gain,
        make_observer,
    )

    lugre = load_config(None, []).observer
    assert lugre.gain is None and injection_gain(lugre) == PAPER_GAIN  # drive's velocity
    inertia, omega = 0.63, 2.0 * math.pi * 2.0
    budget = injection_budget(inertia, omega)
    k = injection_gain(lugre, budget)
    assert k == pytest.approx(inertia * (omega / INJECTION_MARGIN) ** 2 / lugre.model.sigma0)
    assert math.sqrt(k * lugre.model.sigma0 / inertia) == pytest.approx(omega / INJECTION_MARGIN)
    assert 0.0 < k < PAPER_GAIN
    assert injection_gain(lugre, injection_budget(inertia, 1e4)) == PAPER_GAIN  # fast: capped
    gms = ObserverConfig(kind="gms", model=lugre.model)
    stiffness = lugre.model.gms.stiffness * lugre.model.gms.elements
    assert injection_gain(gms, budget) == pytest.approx(min(PAPER_GAIN, budget / stiffness))
    named = ObserverConfig(kind="lugre", gain=0.7, model=lugre.model)
    assert injection_gain(named, budget) == 0.7
    observer = make_observer(lugre, budget)
    assert isinstance(observer, ModelObserver) and observer.gain == k


def test_at_4096_counts_the_default_gain_is_what_the_model_estimate_supports() -> None:
    """The run wires the estimator's own bandwidth into the observer's gain: 4 096 counts
    with the model estimator lower it (its 2 Hz estimate), 65 536 counts do not."""
    from rtctl.config import load_config
    from rtctl.core.estimators import default_bandwidth, loop_bandwidth
    from rtctl.core.observers import PAPER_GAIN, injection_budget, injection_gain

    config = load_config(None, [])
    plant = plant_parameters(config.plant)
    gains = {}
    for counts in (4096, 65536):
        omega = default_bandwidth("model", 2 * math.pi / counts, 1e-3, loop_bandwidth(plant, 4.0))
        gains[counts] = injection_gain(config.observer, injection_budget(plant.inertia, omega))
    assert gains[4096] < 0.25 * PAPER_GAIN and gains[65536] == PAPER_GAIN


def test_a_negative_observer_gain_is_a_config_error() -> None:
    from rtctl.config import load_config
    from rtctl.errors import ConfigError

    with pytest.raises(ConfigError, match=r"observer\.gain"):
        load_config(None, ["observer.gain=-0.1"])
    assert load_config(None, ["observer.gain=null"]).observer.gain is None
    assert load_config(None, ["observer.gain=0.05"]).observer.gain == 0.05
