"""`rtctl identify`'s breakaway ramps at two rates: the plan's faster twins, the joint
simulator's bookkeeping against one ramp's, and what the second rate buys a stiff contact's
vs at a coarse encoder."""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from rtctl.app.identify import ramp_and_twin
from rtctl.app.identify_plan import FAST, companion, plan
from rtctl.config import RunConfig, load_config
from rtctl.core.plant_model import plant_parameters
from rtctl.errors import ConfigError
from rtctl.offline import identify_breakaway
from rtctl.offline.identify_breakaway import (
    LUGRE_LOG_STIFFNESS,
    MODEL_SHARE,
    BreakawaySimulator,
    JointSimulator,
    coarseness,
    fit_breakaway,
    predict_breakaway,
)

COUNTS = 4096
Q = 2.0 * math.pi / COUNTS
# A stiff contact with a small vs (seed 2035's thirteenth LuGre truth): one ramp at 0.02/s
# at 4 096 counts left its vs 49 % off, the edges threaded either way.
TRUTH = {
    "fs": 0.38,
    "fc": 0.2934,
    "vs": 0.00488,
    "sigma0": 2020.0,
    "sigma1": 39.66,
    "sigma2": 0.00664,
}


def _config(*extra: str) -> RunConfig:
    sets = [f"sim.friction.{k}={v}" for k, v in TRUTH.items()]
    return load_config(None, [*sets, f"encoder.counts_per_rev={COUNTS}", *extra])


def test_each_direction_has_a_faster_twin_at_its_own_rate() -> None:
    config = _config()
    experiments = {e.name: e for e in plan(config)}
    for ramp in ("breakaway+", "breakaway-"):
        twin = experiments[companion(ramp)]
        assert twin.name == ramp + FAST
        slow = experiments[ramp].config.controller.params
        fast = twin.config.controller.params
        assert slow["rate"] == config.identify.ramp_rate
        assert fast["rate"] == config.identify.fast_ramp_rate > slow["rate"]
        assert fast["direction"] == slow["direction"]
        assert twin.seconds < experiments[ramp].seconds  # planned to the same 3·Fs
    assert [e.name for e in plan(config)][:3] == ["staircase", "breakaway+", "breakaway-"]
    alone = [e.name for e in plan(_config("identify.fast_ramp_rate=0"))]
    assert alone == ["staircase", "breakaway+", "breakaway-"]


@pytest.mark.parametrize("rate", [0.02, 0.01])
def test_a_twin_no_faster_than_the_ramp_stops_before_anything_moves(rate: float) -> None:
    expected = re.escape("identify.fast_ramp_rate: expected 0 (none) or above")
    with pytest.raises(ConfigError, match=expected):
        plan(_config(f"identify.fast_ramp_rate={rate}"))


@pytest.fixture(scope="module")
def ramps(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    return ramp_and_twin(_config(), tmp_path_factory.mktemp("ramps"))


def _simulator(path: Path) -> BreakawaySimulator:
    plant = plant_parameters(_config().plant)
    return BreakawaySimulator.of_ramp(
        path, Q, TRUTH["fc"], TRUTH["sigma2"], plant, None, 0.9, 12, 2, 2.0
    )


def test_the_joint_residual_is_each_ramp_s_at_its_own_start(ramps: tuple[Path, Path]) -> None:
    slow, fast = _simulator(ramps[0]), _simulator(ramps[1])
    joint = JointSimulator([_simulator(ramps[0]), _simulator(ramps[1])])
    contact = [TRUTH["fs"], 0.006, math.log10(1500.0)]
    for starts in ([0.0, 0.0], [-0.3, 0.2], [0.4, -0.1]):
        for zeta in ([], [0.6]):
            params = np.array([*contact, *starts, *zeta])
            alone = [
                sim.residual(np.array([*contact, start, *zeta]))
                for sim, start in zip((slow, fast), starts, strict=True)
            ]
            np.testing.assert_array_equal(joint.residual(params), np.concatenate(alone))
    joint.zeta = 0.4
    assert slow.zeta != 0.4 and all(r.zeta == 0.4 for r in joint.ramps)


def test_a_start_moves_the_counts_not_the_motion(ramps: tuple[Path, Path]) -> None:
    """Where the load started in its first count shifts its counts by that much and no
    more: a simulator that has kept the motion gives what a fresh one simulates."""
    sim = _simulator(ramps[0])
    contact = [TRUTH["fs"], TRUTH["vs"], math.log10(TRUTH["sigma0"])]
    at_zero = sim.travelled(np.array([*contact, 0.0]))
    shifted = sim.travelled(np.array([*contact, 0.3]))
    np.testing.assert_allclose(shifted - at_zero, 0.3, atol=1e-12)
    fresh = _simulator(ramps[0]).residual(np.array([*contact, 0.3]))
    np.testing.assert_array_equal(sim.residual(np.array([*contact, 0.3])), fresh)


def test_a_prediction_searches_no_stiffer_a_contact_than_the_ramp_s_own_fit(
    ramps: tuple[Path, Path], monkeypatch: pytest.MonkeyPatch
) -> None:
    """Another path's values tested on a ramp fitted at a stiff contact search the stiffness
    ±100× about the fit's, but inside what the fit itself searched: past it a simulation
    costs ten times more and the edges cannot tell the difference."""
    span = LUGRE_LOG_STIFFNESS
    searched: list[tuple[float, float]] = []  # log10 σ0's bounds, each search's
    least_squares = identify_breakaway.least_squares

    def bounded(*args: Any, **kwargs: Any) -> Any:
        lower, upper = kwargs["bounds"]
        searched.append((lower[1], upper[1]))  # (where the load started, log10 σ0, ...)
        return least_squares(*args, **kwargs)

    monkeypatch.setattr(identify_breakaway, "least_squares", bounded)
    plant = plant_parameters(_config().plant)
    fs, vs = TRUTH["fs"], TRUTH["vs"]
    for fitted in (0.5 * 10.0 ** span[1], 2.0 * 10.0 ** span[0], TRUTH["sigma0"]):
        searched.clear()
        miss = predict_breakaway(
            ramps[0], Q, TRUTH["fc"], TRUTH["sigma2"], plant, fs, vs, fitted,
            fs_range=(0.99 * fs, 1.01 * fs), vs_range=(0.8 * vs, 1.2 * vs),
        )  # fmt: skip
        assert math.isfinite(miss) and searched
        own = math.log10(fitted)
        for lower, upper in searched:
            assert lower == pytest.approx(max(own - 2.0, span[0]))
            assert upper == pytest.approx(min(own + 2.0, span[1]))


@pytest.mark.heavy
def test_a_faster_twin_pins_a_stiff_contact_s_vs_down(ramps: tuple[Path, Path]) -> None:
    plant = plant_parameters(_config().plant)
    args = (ramps[0], Q, TRUTH["fc"], TRUTH["sigma2"], plant)
    alone = fit_breakaway(*args)
    joint = fit_breakaway(*args, companions=(ramps[1],))
    assert joint.converged and joint.rms < 1e-3  # both ramps' edges to a cycle
    assert joint.vs == pytest.approx(TRUTH["vs"], rel=0.15)
    assert joint.fs == pytest.approx(TRUTH["fs"], rel=0.005)
    for name in ("fs", "vs"):
        lo, hi = joint.interval[name]
        assert lo <= TRUTH[name] <= hi, (name, lo, hi)
    alone_width, joint_width = (f.interval["vs"][1] - f.interval["vs"][0] for f in (alone, joint))
    # (a third narrower at least: the ramp alone leaves vs 50 % low, inside [0.0022, 0.0063];
    # jointly [0.0040, 0.0065])
    assert joint_width < 0.65 * alone_width
    # the bristles' damping ratio the edges chose, which the written σ1 is got from
    zeta = TRUTH["sigma1"] / (2.0 * math.sqrt(TRUTH["sigma0"] * 0.63))  # 0.56
    lo, hi = joint.interval["damping_ratio"]
    assert lo <= zeta <= hi, (joint.damping_ratio, lo, hi)


def test_the_damping_ratio_s_interval_reaches_the_next_ratio_sampled() -> None:
    """The profile samples the ratio: where a grid ratio stands, the bound lies between it
    and its rejected neighbours, taken as they are (a bound of the standing ratios alone
    was at times one point, with σ1 61 % off); the free refit, where it stands, adds its own
    spread, Z95 of its Jacobian's; never narrower than a factor RATIO_MODEL_FACTOR either
    way of the best's ratio; nothing past the plausible ratios."""
    from scipy.optimize import OptimizeResult

    from rtctl.offline.identify_breakaway import (
        DAMPING_GRID,
        PROFILE_DAMPING_RATIOS,
        RATIO_MODEL_FACTOR,
        BreakawayTrace,
        DampingProfile,
        _ratio_interval,
    )

    period = 0.001
    trace = BreakawayTrace(np.zeros(10), np.arange(8.0), np.arange(8.0) + 0.5, period)
    edges = np.linspace(-1.0, 1.0, 8)

    def free_fit(ratio: float, seconds_per_ratio: float) -> OptimizeResult:
        """A free refit whose ratio moves the edges this much, threading them."""
        jac = np.column_stack([np.ones(8), seconds_per_ratio * edges])
        return OptimizeResult(x=np.array([0.0, ratio]), fun=np.zeros(8), jac=jac)

    grid_fit = OptimizeResult(x=np.zeros(1), fun=np.zeros(8), jac=np.ones((8, 1)))
    third = DAMPING_GRID[2]  # 0.316
    sharp = free_fit(0.8, 10.0)  # a spread of 1e-5: only its ratio counts
    # the best a grid ratio standing alone: the model's factor either way
    alone = DampingProfile(grid_fit, third, [(third, grid_fit)], 0.25, sharp, 0, [])
    assert _ratio_interval(alone, trace) == pytest.approx(
        (third / RATIO_MODEL_FACTOR, third * RATIO_MODEL_FACTOR)
    )
    # the best the free refit at 0.8, the grid's third standing too: down to the ratio
    # sampled below it (the held 0.25), up to the plausible end
    both = DampingProfile(sharp, 0.8, [(third, grid_fit), (0.8, sharp)], 0.25, sharp, 0, [])
    assert _ratio_interval(both, trace) == (0.25, PROFILE_DAMPING_RATIOS[1])
    # a free refit the edges see little of: its ratio ± Z95·sd, sd from its Jacobian with
    # the edges' scatter a cycle's quantisation (period/√12)
    loose = free_fit(0.2, 7.5e-4)
    sd = math.sqrt(period**2 / 12.0 / float(np.sum((7.5e-4 * edges) ** 2)))
    lo, hi = _ratio_interval(DampingProfile(loose, 0.2, [(0.2, loose)], 0.25, loose, 0, []), trace)
    assert 0.2 + 1.959964 * sd > 0.2 * RATIO_MODEL_FACTOR
    assert lo == PROFILE_DAMPING_RATIOS[0]
    assert hi == pytest.approx(0.2 + 1.959964 * sd, rel=1e-4)


def test_a_value_s_interval_carries_the_ratios_the_model_cannot_rule_out() -> None:
    """The edges trade the damping ratio against vs: every fit of the profile at a ratio
    inside the ratio's interval (model floor included) gives its Fs, vs and stiffness to
    their intervals, not only those the edges did not reject."""
    from scipy.optimize import OptimizeResult

    from rtctl.offline.identify_breakaway import DampingProfile, _profile_values

    def at(vs: float) -> OptimizeResult:
        return OptimizeResult(x=np.array([0.3, vs, 3.0, 0.0]))

    fits = [(0.25, at(0.010)), (0.1, at(0.007)), (0.178, at(0.008)), (0.562, at(0.013))]
    best = fits[0][1]
    profile = DampingProfile(best, 0.25, [(0.25, best)], 0.25, best, 0, fits)
    values = _profile_values(profile, (0.125, 0.5))
    assert values["vs"] == [0.010, 0.008]  # 0.1 and 0.562 outside the ratio's interval
    assert values["fs"] == [0.3, 0.3] and values["stiffness"] == [3.0, 3.0]


@pytest.mark.heavy
def test_fs_s_interval_follows_the_vs_the_edges_allow(ramps: tuple[Path, Path]) -> None:
    """One ramp alone leaves this contact's vs loose: refits with vs held across its
    interval trade Fs against it (a smaller vs, a larger Fs), and the Fs of those the edges
    allow span the best's; a vs interval of one point refits nothing."""
    from scipy.optimize import least_squares

    from rtctl.offline.identify_breakaway import _fs_along_vs

    sim = JointSimulator([_simulator(ramps[0])])
    lower, upper = [TRUTH["fc"], 1e-4, 1.0, -0.5], [1.0, 1.0, 6.0, 0.5]
    scale = [0.05, 0.005, 0.3, 0.2]
    start = np.array([TRUTH["fs"], TRUTH["vs"], math.log10(TRUTH["sigma0"]), 0.0])
    best = least_squares(sim.residual, start, bounds=(lower, upper), x_scale=scale, diff_step=1e-5)
    box = ((lower, upper), scale)
    fs, vs = float(best.x[0]), float(best.x[1])
    pinned = _fs_along_vs(sim, best, (vs, vs), box)
    assert pinned.fs == (fs, fs) and pinned.spent == 0
    wide = _fs_along_vs(sim, best, (0.5 * vs, 2.0 * vs), box)
    assert wide.spent > 0 and wide.fs[0] < fs < wide.fs[1]


# A GMS truth of seed 2035 (its 38th), at 4 096 counts
GMS_TRUTH = {
    "kind": "gms",
    "fs": 0.3578,
    "fc": 0.2986,
    "vs": 0.0225,
    "sigma2": 0.0275,
    "gms.stiffness": 10.71,
    "gms.attraction": 0.01295,
}


def test_a_gms_ramp_from_the_recording_s_start_crosses_the_rig_s_edges(tmp_path: Path) -> None:
    """The elements, nearly undamped, ring from the ramp's start on through the fitted
    stretch: simulated from the recording's start (from_start), the true contact crosses
    every count on the rig's cycle, slow ramp and twin (the encoder rounds, so within 1.5);
    from rest at 0.9·Fc, as the breakaway fit still starts, it misses by over 20 cycles."""
    import dataclasses

    sets = [f"sim.friction.{k}={v}" for k, v in GMS_TRUTH.items()]
    config = load_config(None, [*sets, f"encoder.counts_per_rev={COUNTS}"])
    plant = plant_parameters(config.plant)
    gms = dataclasses.replace(
        config.observer.model.gms,
        stiffness=GMS_TRUTH["gms.stiffness"],
        attraction=GMS_TRUTH["gms.attraction"],
    )
    contact = [GMS_TRUTH["fs"], GMS_TRUTH["vs"], math.log10(GMS_TRUTH["gms.stiffness"])]
    args = (Q, GMS_TRUTH["fc"], GMS_TRUTH["sigma2"], plant, gms, 0.9, 12, 10, 2.0)
    for path in ramp_and_twin(config, tmp_path):
        missed = {}
        for from_start in (True, False):
            sim = BreakawaySimulator.of_ramp(path, *args, from_start=from_start)
            assert sim.trace.approach.size > 1000  # the ramp's climb to 0.9·Fc
            # where in its count the load was when the stretch began: the best start
            missed[from_start] = min(
                float(np.max(np.abs(sim.residual(np.array([*contact, start])))))
                for start in np.linspace(-0.5, 0.5, 2001)
            )
        period = config.period_s
        assert missed[True] <= 1.5 * period < 20.0 * period < missed[False], missed


def _stepped_from_rest(sim: BreakawaySimulator, fs: float, vs: float, k: float) -> np.ndarray:
    """A GMS candidate by the plant's steps the whole way from the recording's start, its
    elements unloaded: what BreakawaySimulator's from_start stands for."""
    import dataclasses

    from rtctl.config import FrictionParams
    from rtctl.core.plant import Plant
    from rtctl.friction.models import GmsFriction

    assert sim.gms is not None
    gms = dataclasses.replace(sim.gms, stiffness=k)
    params = FrictionParams(fs=fs, fc=sim.fc, vs=vs, sigma2=sim.sigma2, gms=gms)
    plant, trace = Plant(sim.plant, GmsFriction(params)), sim.trace
    climb = trace.approach
    plant.positions(climb.tolist(), trace.period, sim.substeps, climb.size + 1, math.inf)
    origin = plant.position
    past_last = (trace.levels[-1] + 1.5) * sim.q + origin
    moved = plant.positions(trace.u.tolist(), trace.period, sim.substeps, sim.horizon, past_last)
    return np.array(moved) - origin


@pytest.mark.heavy
def test_a_gms_candidate_s_stuck_climb_in_closed_form_is_the_plant_s_from_rest(
    tmp_path: Path,
) -> None:
    """From the recording's start, a candidate is had in closed form for as long as every
    element surely stays stuck, and by the plant's steps from there: the same positions
    (to rounding) and the same length as stepping the plant the whole way, at the truth,
    off it either way, and where Fs is so low an element slips on the approach (which is
    then stepped)."""
    import dataclasses

    sets = [f"sim.friction.{k}={v}" for k, v in GMS_TRUTH.items()]
    config = load_config(None, [*sets, f"encoder.counts_per_rev={COUNTS}"])
    plant = plant_parameters(config.plant)
    gms = dataclasses.replace(config.observer.model.gms, attraction=GMS_TRUTH["gms.attraction"])
    fs, fc, vs, k = (GMS_TRUTH[name] for name in ("fs", "fc", "vs", "gms.stiffness"))
    args = (Q, fc, GMS_TRUTH["sigma2"], plant, gms, 0.9, 12, 2, 2.0)
    candidates = [(fs, vs, k), (1.05 * fs, 0.5 * vs, 1.3 * k), (1.01 * fc, 2.0 * vs, 0.7 * k)]
    low = (0.5 * fc, vs, k)  # its elements slip below 0.9·Fc, on the way to the stretch
    for path in ramp_and_twin(config, tmp_path):
        sim = BreakawaySimulator.of_ramp(path, *args, from_start=True)
        stuck = sim._stuck(dataclasses.replace(gms, stiffness=k))
        assert stuck is not None
        # the truth's elements stay stuck past the stretch's start: the closed form is used
        assert stuck.stuck_for(min(gms.alphas()) * fs / k) > sim.trace.approach.size + 100
        for candidate in [*candidates, low]:
            ours = sim._position(candidate[0], candidate[1], math.log10(candidate[2]), 0.0, 2.0)
            theirs = _stepped_from_rest(sim, *candidate)
            assert ours.size == theirs.size
            np.testing.assert_allclose(ours, theirs, rtol=0.0, atol=1e-12)


# seed 2057's 84th case: at 1 024 counts its ramps' fit put Fs 1.9 % high inside the ±0.5 %
# measured at 4 096 counts (vs is not determined there: identify flags it)
COARSE_TRUTH = {
    "fs": 0.55961,
    "fc": 0.39889,
    "vs": 0.0045873,
    "sigma0": 1851.448,
    "sigma1": 29.29157,
    "sigma2": 0.0059233,
}


@pytest.mark.heavy
def test_a_coarse_encoder_s_ramp_intervals_are_floored_by_its_count_not_the_4096_one(
    tmp_path: Path,
) -> None:
    counts = 1024
    sets = [f"sim.friction.{k}={v}" for k, v in COARSE_TRUTH.items()]
    config = load_config(None, [*sets, f"encoder.counts_per_rev={counts}"])
    slow, fast = ramp_and_twin(config, tmp_path)
    q = 2.0 * math.pi / counts
    plant = plant_parameters(config.plant)
    fc, sigma2 = COARSE_TRUTH["fc"], COARSE_TRUTH["sigma2"]
    found = fit_breakaway(slow, q, fc, sigma2, plant, companions=(fast,), scan=True)
    assert found.converged
    for name in ("fs", "vs"):
        lo, hi = found.interval[name]
        share = coarseness(q) * MODEL_SHARE[name]
        value = getattr(found, name)
        assert lo <= value * (1.0 - share) + 1e-12 and hi >= value * (1.0 + share) - 1e-12
    lo, hi = found.interval["fs"]
    assert lo <= COARSE_TRUTH["fs"] <= hi, (lo, hi)
