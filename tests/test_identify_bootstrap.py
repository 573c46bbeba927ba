"""The staircase's bias measured at a simulated rig (rtctl.app.identify_bootstrap), and how the
directions' fits are combined and handed to the ramps (rtctl.app.identify_directions)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from rtctl.app import identify_bootstrap as bootstrap
from rtctl.app import identify_directions as directions
from rtctl.app.identify_plan import plan
from rtctl.app.run import execute
from rtctl.config import load_config
from rtctl.core.plant_model import plant_parameters
from rtctl.offline import identify_fit as fit


def _fit(fc: float, fs: float, vs: float, sigma2: float, half: float) -> fit.StaticFit:
    values = {"fc": fc, "fs": fs, "vs": vs, "sigma2": sigma2}
    interval = {n: (x - half * x, x + half * x) for n, x in values.items()}
    return fit.StaticFit(fc, fs, vs, sigma2, interval, 0.0, 0.0, 10)


def test_an_interval_reaches_past_the_value_less_its_bias() -> None:
    # a fit of the simulated rig that comes out low says the rig's value is higher
    assert bootstrap.widened((0.98, 1.02), -0.1) == pytest.approx((0.98, 1.17))
    assert bootstrap.widened((0.98, 1.02), 0.1) == pytest.approx((0.83, 1.02))
    assert bootstrap.widened((0.98, 1.02), math.nan) == (0.98, 1.02)
    widened = bootstrap.widen_static(_fit(0.3, 0.4, 0.01, 0.02, 0.01), {"fs": -0.02})
    assert widened.interval["fs"] == pytest.approx((0.396, 0.404 + 0.03))
    assert widened.interval["fc"] == pytest.approx((0.297, 0.303))  # no bias: as it was
    assert widened.fs == 0.4  # the value is not moved


def test_the_directions_vs_and_sigma2_combine_by_inverse_variance() -> None:
    pos = _fit(0.3, 0.4, 0.010, 0.020, 0.01)
    neg = _fit(0.25, 0.35, 0.010 * 1.0001, 0.021, 0.02)
    both = directions.combined(_fit(0.27, 0.37, 0.5, 0.5, 0.01), {"positive": pos, "negative": neg})
    w_pos, w_neg = 1.0 / (0.01 * 0.020) ** 2, 1.0 / (0.02 * 0.021) ** 2
    assert both.sigma2 == pytest.approx((w_pos * 0.020 + w_neg * 0.021) / (w_pos + w_neg))
    lo, hi = both.interval["sigma2"]
    assert (hi - lo) / 2.0 == pytest.approx(0.0005)  # the directions' spread, wider than noise
    assert both.vs == pytest.approx(0.010, rel=1e-4)
    lo, hi = both.interval["vs"]
    noise = fit.Z95 / math.sqrt(sum((fit.Z95 / (h * 0.010)) ** 2 for h in (0.01, 0.02)))
    assert (hi - lo) / 2.0 == pytest.approx(noise, rel=1e-3)
    assert both.fc == 0.27 and both.fs == 0.37  # the pooled fit's own, untouched


def test_each_ramp_is_fitted_from_its_direction_s_curve_where_the_staircase_splits_them() -> None:
    pooled = _fit(0.28, 0.38, 0.01, 0.02, 0.01)
    apart = {
        "positive": _fit(0.30, 0.40, 0.01, 0.02, 0.001),
        "negative": _fit(0.25, 0.35, 0.01, 0.02, 0.001),
    }
    assert directions.staircase_split(apart)
    curves = directions.ramp_curves(pooled, apart, {"breakaway+": 0.5}, split=True)
    assert curves == {"breakaway+": apart["positive"], "breakaway-": apart["negative"]}
    overlapping = {name: _fit(s.fc, s.fs, s.vs, s.sigma2, 0.2) for name, s in apart.items()}
    assert not directions.staircase_split(overlapping)
    curves = directions.ramp_curves(pooled, overlapping, {"breakaway+": 0.29}, split=False)
    assert curves["breakaway+"].fc == 0.29 and curves["breakaway+"].fs == pooled.fs
    assert curves["breakaway-"] == pooled


@pytest.mark.heavy
def test_the_bootstrap_of_the_rig_s_own_friction_is_the_staircase_fit_s_own_miss(
    tmp_path: Path,
) -> None:
    """Given the truth as the identified values, the simulated rig is the rig itself (the
    same simulator, deterministic): the bias it measures is exactly what the staircase's fit
    of the rig misses the truth by, each direction's too. A key the rig is simulated with
    that the config does not carry through (the other side's Fs, δ, the sensing) breaks it."""
    truth = {"fs": 0.42, "fc": 0.3, "vs": 0.016, "sigma2": 0.025, "sigma0": 1500.0}
    truth |= {"fs_negative": 0.36, "fc_negative": 0.27, "stribeck_exponent": 1.5}
    sensing = ["encoder.counts_per_rev=65536", "encoder.velocity_source=pll"]
    config = load_config(None, [*(f"sim.friction.{k}={v}" for k, v in truth.items()), *sensing])
    plant = plant_parameters(config.plant)
    damping_per_gain = plant.damping / plant.input_gain
    stair = plan(config)[0]
    execute(stair.config, tmp_path / "staircase.mcap")
    reference = stair.config.reference
    q = 2.0 * math.pi / config.encoder.counts_per_rev
    levels = fit.staircase_levels(
        tmp_path / "staircase.mcap",
        reference.levels,
        reference.dwell_s,
        config.identify.settle_s,
        q,
    )
    measure = bootstrap.staircase_measure(damping_per_gain, 1.5, split=True)
    missed = {n: v - truth[n] for n, v in measure(levels).items()}
    given = {n: float(truth[n]) for n in missed}
    written = {**truth, "sigma1": config.sim.friction.sigma1}
    # the rig's config as a user's would be: its sim section the default, not the truth
    simulated = bootstrap.simulated_levels(load_config(None, sensing), "lugre", written)
    bias = bootstrap.bias_of(simulated, measure, given)
    assert set(bias) == set(missed)
    assert set(bias) == {*fit.NAMES, "fc_negative", "fs_negative", "stribeck_exponent"}
    for name, value in missed.items():
        assert bias[name] == pytest.approx(value, abs=1e-12), name
    assert np.abs(list(missed.values())).max() > 0.0  # the method is biased at all


def test_the_identified_rig_is_simulated_whatever_the_rig_s_backend() -> None:
    rig = load_config(None, ["backend=can", "can.interface=socketcan", "can.channel=can0"])
    written = {"fc": 0.2, "fs": 0.3, "vs": 0.02, "sigma2": 0.01, "fs_negative": None}
    simulated = bootstrap.identified_rig(rig, "lugre", written)
    assert simulated.backend == "sim" and simulated.can.interface == "virtual"
    assert simulated.sim.friction.fs == 0.3 and simulated.sim.friction.fs_negative is None
    assert simulated.encoder == rig.encoder and simulated.plant == rig.plant
    # a rehearsal's plant mismatch and injected faults are not the rig as identified
    rehearsal = ["sim.faults.drop_feedback=0.2", "sim.plant={inertia: 0.7}"]
    simulated = bootstrap.identified_rig(load_config(None, rehearsal), "lugre", written)
    assert simulated.sim.plant is None
    assert simulated.sim.faults == load_config(None, []).sim.faults
