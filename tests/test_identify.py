"""`rtctl identify`: the fits against closed forms, the plan's refusals before anything moves,
a fault mid-experiment, and the whole identification of a simulated rig whose friction is not
the paper's, against its truth."""

from __future__ import annotations

import dataclasses
import json
import math
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from scipy import stats

from rtctl.app import identify_directions as directions
from rtctl.app.identify import IdentifyError, fragment, identify
from rtctl.app.identify_plan import plan, staircase_plan
from rtctl.app.identify_precision import PRECISION, beyond, reach
from rtctl.app.run import execute
from rtctl.config import load_config
from rtctl.core.excitations import CommandRamp
from rtctl.errors import ConfigError
from rtctl.offline import identify_contact as contact
from rtctl.offline import identify_fit as fit


def test_the_static_fit_recovers_an_exact_curve_with_tight_intervals() -> None:
    truth = np.array([0.3, 0.42, 0.015, 0.025])
    speeds = np.geomspace(0.002, 1.0, 10)
    levels = [
        fit.Level(
            s * v,
            s * v,
            float(fit.static_curve(truth, np.array([s * v]))[0]) + 0.1 * s * v,
            100,
            5.0,
        )
        for v in speeds
        for s in (1.0, -1.0)
    ]
    result = fit.fit_static(levels, damping_per_gain=0.1)  # the plant's own B/b taken out
    for name, value in zip(fit.NAMES, truth, strict=True):
        assert getattr(result, name) == pytest.approx(value, rel=1e-6)
        floor = fit.LEVELS_FLOOR * value  # no residual: no doubt beyond the levels' floor
        assert result.interval[name] == pytest.approx((value - floor, value + floor), rel=1e-6)
    assert result.holdout_rms < 1e-9


def _levels(truth: np.ndarray, exponent: float, noise: float, seed: int) -> list[fit.Level]:
    rng = np.random.default_rng(seed)
    return [
        fit.Level(
            s * v,
            s * v,
            float(fit.static_curve(truth, np.array([s * v]), exponent)[0])
            + noise * rng.standard_normal(),
            100,
            5.0,
        )
        for v in np.geomspace(0.002, 1.0, 10)
        for s in (1.0, -1.0)
    ]


@pytest.mark.parametrize("exponent", [0.5, 1.0, 3.0])
def test_a_curve_of_another_shape_is_fitted_with_its_exponent(exponent: float) -> None:
    """Levels of a Stribeck curve with δ ≠ 2 (noise 1e-4 of the command): the paper's δ = 2
    fits them worse beyond chance, so δ is fitted, and every value lands on the truth."""
    truth = np.array([0.3, 0.42, 0.015, 0.025])
    result = fit.fit_static(_levels(truth, exponent, 1e-4, 1), 0.0, shape=True)
    assert result.exponent == pytest.approx(exponent, rel=0.05)
    assert result.shape.startswith("fitted")
    for name, value in zip(fit.NAMES, truth, strict=True):
        assert getattr(result, name) == pytest.approx(value, rel=0.02), name
    lo, hi = result.interval["stribeck_exponent"]
    assert lo <= exponent <= hi


@pytest.mark.parametrize("seed", [1, 2])
def test_a_heavy_tailed_curve_in_noise_is_fitted_with_its_exponent(seed: int) -> None:
    """δ = 0.7 under noise 6e-3: δ = 2 misses the levels only about twice as far as a free
    δ does (not SHAPE_GAIN's four times), as a paper's contact's can by the loop's misfits;
    but the free δ's interval leaves 2 far out, so it is taken."""
    truth = np.array([0.3, 0.45, 0.02, 0.02])
    result = fit.fit_static(_levels(truth, 0.7, 6e-3, seed), 0.0, shape=True)
    assert result.shape.startswith("fitted")
    times = float(result.shape.split("misses the levels ")[1].split("×")[0])
    assert times < 1.0 / fit.SHAPE_GAIN  # taken by the interval, not by the gain
    lo, hi = result.interval["stribeck_exponent"]
    assert lo <= 0.7 <= hi and hi < 2.0 * (1.0 - fit.SHAPE_FAR)


def test_the_paper_s_shape_is_kept_where_a_free_one_fits_no_better() -> None:
    truth = np.array([0.3, 0.42, 0.015, 0.025])
    result = fit.fit_static(_levels(truth, 2.0, 1e-4, 2), 0.0, shape=True)
    assert result.exponent == 2.0 and result.shape.startswith("the paper's 2")
    lo, hi = result.interval["stribeck_exponent"]
    assert lo <= 2.0 <= hi


def test_a_shape_s_interval_holds_the_delta_written_and_the_model_s_error(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A free δ of 2.11 inside ±1.5 % that fits the levels not much better than the paper's
    2 (a loop's misfit read as a shape): δ is written 2, and its interval holds 2 and spans
    the free δ by LEVELS_SHAPE_FACTOR either way, not the free fit's ±1.5 %. A clean curve of
    δ 3, taken: its interval no narrower than that factor either."""
    truth = np.array([0.3, 0.42, 0.015, 0.025])
    levels = _levels(truth, 2.0, 1e-4, 2)
    real_fit_shape = fit._fit_shape

    def misread(v: np.ndarray, f: np.ndarray, start: np.ndarray) -> Any:
        params, half, rms, _ = real_fit_shape(v, f, start)
        params, half = params.copy(), half.copy()
        params[4], half[4] = 2.11, 0.03
        return params, half, 0.5 * rms, 1e-6  # significant, not by far (SHAPE_GAIN)

    monkeypatch.setattr(fit, "_fit_shape", misread)
    kept = fit.fit_static(levels, 0.0, shape=True)
    assert kept.exponent == 2.0 and kept.shape.startswith("the paper's 2")
    assert kept.interval["stribeck_exponent"] == pytest.approx(
        (2.11 / fit.LEVELS_SHAPE_FACTOR, 2.11 * fit.LEVELS_SHAPE_FACTOR)
    )
    monkeypatch.setattr(fit, "_fit_shape", real_fit_shape)
    taken = fit.fit_static(_levels(truth, 3.0, 1e-4, 1), 0.0, shape=True)
    lo, hi = taken.interval["stribeck_exponent"]
    assert lo == pytest.approx(taken.exponent / fit.LEVELS_SHAPE_FACTOR)
    assert hi == pytest.approx(taken.exponent * fit.LEVELS_SHAPE_FACTOR)


def test_a_shape_kept_at_the_paper_s_widens_the_values_to_what_the_levels_allow(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Levels of δ 1.3 in noise 5e-3 (seed 2) that a free δ fits no significantly better:
    δ is kept at 2, and Fs fitted with it misses the truth by more than its own interval;
    refitted at the δ ends the levels do not reject, Fs's interval reaches the truth."""
    truth = np.array([0.3, 0.42, 0.015, 0.025])
    levels = _levels(truth, 1.3, 5e-3, 2)
    profiled = fit.fit_static(levels, 0.0, shape=True)
    monkeypatch.setattr(fit, "PLAUSIBLE_SHAPES", (2.0, 2.0))  # no δ end to refit at
    held = fit.fit_static(levels, 0.0, shape=True)
    assert held.exponent == profiled.exponent == 2.0
    lo, hi = held.interval["fs"]
    assert not lo <= truth[1] <= hi
    lo, hi = profiled.interval["fs"]
    assert lo <= truth[1] <= hi
    for name in fit.NAMES:  # the profile only ever widens
        assert profiled.interval[name][0] <= held.interval[name][0]
        assert profiled.interval[name][1] >= held.interval[name][1]


def test_the_shape_s_ends_are_its_interval_inside_the_plausible_exponents() -> None:
    low, high = fit.PLAUSIBLE_SHAPES
    assert fit.shape_ends(2.0, None) == (low, high)  # δ not fitted: every plausible one
    assert fit.shape_ends(2.0, (-1e6, 1e6)) == (low, high)
    assert fit.shape_ends(2.0, (-math.inf, math.nan)) == (low, high)
    assert fit.shape_ends(2.0, (1.0, 3.0)) == (1.0, 3.0)
    assert fit.shape_ends(2.0, (1.95, 2.06)) == ()  # too close to move anything
    assert fit.shape_ends(1.0, (0.99, 3.0)) == (3.0,)


def test_a_shape_profile_keeps_what_the_data_allow_and_tries_halfway() -> None:
    tried: list[float] = []

    def standing(shape: float) -> float | None:
        tried.append(shape)
        return shape if 1.0 <= shape <= 3.0 else None

    assert fit.shape_profile(2.0, (0.5, 4.0), standing) == [1.0, pytest.approx(8.0**0.5)]
    assert tried == [0.5, 1.0, 4.0, pytest.approx(8.0**0.5)]
    assert fit.shape_profile(2.0, (0.5, 4.0), standing, halfway=False) == []
    assert fit.shape_profile(2.0, (0.1, 3.0), standing) == [3.0]  # halfway (0.45) rejected


def test_a_fit_held_elsewhere_stands_by_the_f_test() -> None:
    assert fit.fits_as_well(1.0, 1.0, 10)
    # F(1, 10) at 95 % is 4.96: the sum of squares may grow by 4.96 / 10 of the variance
    assert fit.fits_as_well(math.sqrt(1.49), 1.0, 10)
    assert not fit.fits_as_well(math.sqrt(1.51), 1.0, 10)
    assert not fit.fits_as_well(math.nan, 1.0, 10)
    assert not fit.fits_as_well(1.0, 1.0, 0)


def test_fast_levels_alone_pin_fc_and_sigma2_once_fs_and_vs_are_held() -> None:
    """Only levels far above vs (a coarse encoder's staircase): Fs and vs from elsewhere
    (the breakaway path) held, Fc and σ2 come out exact with finite, tight intervals."""
    truth = np.array([0.11, 0.15, 0.011, 0.025])
    rng = np.random.default_rng(5)
    speeds = np.geomspace(0.08, 1.0, 8)
    levels = [
        fit.Level(
            s * v,
            s * v,
            float(fit.static_curve(truth, np.array([s * v]))[0]) + 1e-5 * rng.standard_normal(),
            100,
            5.0,
        )
        for v in speeds
        for s in (1.0, -1.0)
    ]
    held = fit.fit_static(levels, damping_per_gain=0.0, fs=0.15, vs=0.011)
    assert (held.fs, held.vs) == (0.15, 0.011)
    for name, value in (("fc", 0.11), ("sigma2", 0.025)):
        lo, hi = held.interval[name]
        assert lo <= value <= hi and hi - lo < 0.01 * value


def test_a_held_fit_s_intervals_are_the_textbook_t_intervals_of_its_few_levels() -> None:
    """Far above vs the held curve is linear, F = Fc·sign(v) + σ2·v: its 95 % intervals are
    ordinary least squares' b ± t(0.975, n − 2)·se. On six levels (four degrees of freedom)
    that quantile is 2.78; the normal 1.96 would make them 30 % short."""
    truth = np.array([0.2, 0.3, 0.01, 0.02])
    rng = np.random.default_rng(11)
    v = np.array([s * x for x in (0.4, 0.9, 2.0) for s in (1.0, -1.0)])
    f = fit.static_curve(truth, v) + 1e-3 * rng.standard_normal(v.size)
    levels = [fit.Level(x, x, float(y), 500, 6.0) for x, y in zip(v, f, strict=True)]
    held = fit.fit_static(levels, damping_per_gain=0.0, fs=0.3, vs=0.01)
    design = np.column_stack([np.sign(v), v])
    b, rss, _, _ = np.linalg.lstsq(design, f, rcond=None)
    dof = v.size - 2
    se = np.sqrt(np.diag(np.linalg.inv(design.T @ design)) * rss[0] / dof)
    t = stats.t.ppf(0.975, dof)
    for i, name in enumerate(("fc", "sigma2")):
        lo, hi = held.interval[name]
        assert getattr(held, name) == pytest.approx(b[i], rel=1e-5)
        assert (lo, hi) == pytest.approx((b[i] - t * se[i], b[i] + t * se[i]), rel=1e-5)


def test_no_static_interval_is_narrower_than_the_levels_floor() -> None:
    """Levels without scatter give a Jacobian interval of rounding; the levels' own bias is
    not in their scatter, so each value's interval is LEVELS_FLOOR of it either way."""
    truth = np.array([0.2, 0.3, 0.01, 0.02])
    v = np.array([s * x for x in (0.4, 0.9, 2.0) for s in (1.0, -1.0)])
    f = fit.static_curve(truth, v)
    levels = [fit.Level(x, x, float(y), 500, 6.0) for x, y in zip(v, f, strict=True)]
    held = fit.fit_static(levels, damping_per_gain=0.0, fs=0.3, vs=0.01)
    for name, value in (("fc", 0.2), ("sigma2", 0.02)):
        share = fit.LEVELS_FLOOR * value
        assert held.interval[name] == pytest.approx((value - share, value + share), rel=1e-6)


def test_levels_caught_in_stick_slip_or_not_held_are_left_out() -> None:
    truth = np.array([0.3, 0.42, 0.015, 0.025])
    good = [
        fit.Level(v, v, float(fit.static_curve(truth, np.array([v]))[0]), 100, 5.0)
        for v in np.geomspace(0.002, 1.0, 10)
    ]
    stuck = fit.Level(0.004, 0.004, 0.2, 30, 5.0)  # below Coulomb: stuck half the time
    slow = fit.Level(0.008, 0.004, 0.35, 30, 5.0)  # half the speed asked: not held
    # on the curve's mean speed and above Coulomb, but its counts went back: it vibrated
    # through zero speed (a coarse encoder's slowest levels), so its mean is no one's
    back = fit.Level(0.003, 0.003, 0.33, 40, 15.0, reversals=12)
    kept = fit.sliding([*good, stuck, slow, back], 0.0)
    assert stuck not in kept and slow not in kept and back not in kept
    assert len(kept) == len(good)
    assert fit.fit_static([*good, stuck, slow, back], 0.0).fs == pytest.approx(0.42, rel=1e-6)


def test_a_contact_softer_one_way_keeps_that_way_s_levels_and_loses_only_the_stuck() -> None:
    positive = np.array([0.3, 0.42, 0.015, 0.025])
    negative = np.array([0.285, 0.40, 0.015, 0.025])  # 5 % softer: beyond the 2 % margin
    speeds = np.geomspace(0.002, 1.0, 10)
    good = [
        fit.Level(v, v, float(fit.static_curve(positive, np.array([v]))[0]), 100, 5.0)
        for v in speeds
    ] + [
        fit.Level(-v, -v, float(fit.static_curve(negative, np.array([-v]))[0]), 100, 5.0)
        for v in speeds
    ]
    stuck = fit.Level(-0.004, -0.004, -0.2, 30, 5.0)
    kept = fit.sliding([*good, stuck], 0.0)
    assert kept == good


def test_a_contact_softer_one_way_keeps_its_few_fast_levels() -> None:
    """1 024 counts: only the three fastest levels each way count fast enough to be fitted.
    A contact 15 % softer one way keeps all six (a line through both ways had marked the
    softer way's as stuck, and identify refused the rig)."""
    positive = np.array([0.18, 0.3, 0.01, 0.006])
    negative = np.array([0.21, 0.3, 0.01, 0.006])
    speeds = (0.25, 0.5, 1.0)
    levels = [
        fit.Level(s * v, s * v, float(fit.static_curve(p, np.array([s * v]))[0]), 100, 2.0)
        for p, s in ((positive, 1.0), (negative, -1.0))
        for v in speeds
    ]
    assert fit.sliding(levels, 0.0) == levels


def test_a_large_vs_keeps_the_levels_just_above_it() -> None:
    """vs 0.035 rad/s: the levels at 0.016 and 0.032 rad/s are still on the Stribeck curve.
    The Coulomb + viscous line is drawn through the fastest levels alone, so those and the
    ones above vs are kept, and only the slow levels caught in stick-slip (their mean friction
    below Coulomb's) are screened out. (One fast level was not held, as at 4 096 counts.)"""
    truth = np.array([0.0965, 0.162, 0.035, 0.012])
    speeds = [v for v in np.geomspace(0.002, 1.0, 10) if not 0.4 < v < 0.6]

    def on_curve(v: float, share: float = 1.0) -> fit.Level:
        return fit.Level(v, v, share * float(fit.static_curve(truth, np.array([v]))[0]), 100, 5.0)

    good = [on_curve(s * v) for v in speeds if v > 0.01 for s in (1.0, -1.0)]
    stuck = [on_curve(s * v, 0.55) for v in speeds if v < 0.01 for s in (1.0, -1.0)]
    kept = fit.sliding([*stuck, *good], 0.0)
    assert kept == good
    result = fit.fit_static([*stuck, *good], 0.0)
    assert result.vs == pytest.approx(0.035, rel=1e-3)


def test_a_level_still_settling_is_left_out_unless_its_drift_is_within_counting() -> None:
    truth = np.array([0.3, 0.42, 0.015, 0.025])
    good = [
        fit.Level(v, v, float(fit.static_curve(truth, np.array([v]))[0]), 100, 5.0)
        for v in np.geomspace(0.002, 1.0, 10)
    ]
    # mean velocity 10 % of its target apart between the window's halves: still settling
    settling = fit.Level(0.004, 0.0039, 0.36, 100, 2.0, drift_velocity=0.1)
    creeping = fit.Level(0.006, 0.006, 0.37, 100, 2.0, drift_command=-0.05)
    # 10 % apart too, but with 20 counts a half is known to a count in ten: kept
    coarse = fit.Level(0.005, 0.005, 0.40, 20, 2.0, drift_velocity=0.1)
    kept = fit.sliding([*good, settling, creeping, coarse], 0.0)
    assert settling not in kept and creeping not in kept and coarse in kept


def test_a_window_counts_its_steps_against_the_target_as_reversals() -> None:
    t = np.arange(0.0, 1.0, 0.001)
    forward = np.floor(20.0 * t)
    wobbly = forward.copy()
    wobbly[510:530] -= 1  # back a count for 20 ms, then on again: one step back
    for target, sign in ((0.02, 1.0), (-0.02, -1.0)):
        assert fit.window_level(target, t, sign * forward, np.ones(t.size), 0.001).reversals == 0
        assert fit.window_level(target, t, sign * wobbly, np.ones(t.size), 0.001).reversals == 1


def test_a_window_s_drift_is_its_halves_difference() -> None:
    rad_per_count, dt = 0.001, 0.001
    t = np.arange(0.0, 2.0, dt)
    steady = np.floor(0.05 * t / rad_per_count)  # 50 counts/s throughout
    level = fit.window_level(0.05, t, steady, np.full(t.size, 0.3), rad_per_count)
    assert level.velocity == pytest.approx(0.05, rel=1e-3)
    assert abs(level.drift_velocity) < 1e-2 and level.drift_command == 0.0
    # 40 counts/s in the first second, 60 in the second; the command 0.30 then 0.33
    position = np.where(t < 1.0, 0.04 * t, 0.04 + 0.06 * (t - 1.0))
    u = np.where(t < 1.0, 0.30, 0.33)
    level = fit.window_level(0.05, t, np.floor(position / rad_per_count), u, rad_per_count)
    assert level.drift_velocity == pytest.approx(0.02 / 0.05, rel=0.05)
    assert level.drift_command == pytest.approx(0.03 / 0.315, rel=0.02)
    assert not fit.held(level)


def test_presliding_stiffness_from_a_sine_and_undetermined_within_a_count(tmp_path: Path) -> None:
    # a stiffness a fine encoder resolves; inertia's share J·ω² taken out
    from rtctl.app.run import execute

    config = load_config(
        None,
        [
            "duration_s=4",
            "observer.kind=none",
            "encoder.counts_per_rev=4194304",
            "reference.kind=constant",
            "controller.kind=rtctl.core.excitations:CommandSine",
            "controller.params={amplitude: 0.14, frequency_hz: 1.0}",
        ],
    )
    execute(config, tmp_path / "sine.mcap")
    q = 2 * math.pi / 4194304
    pre = contact.presliding(tmp_path / "sine.mcap", 1.0, 0.14, 0.63, q)
    assert pre.determined
    assert pre.stiffness == pytest.approx(1000.0, rel=0.1)  # LuGre's σ0, the paper's
    coarse = contact.presliding(tmp_path / "sine.mcap", 1.0, 0.14, 0.63, 2 * math.pi / 4096)
    assert not coarse.determined and coarse.interval[1] == math.inf
    chosen, why = contact.choose_stiffness(coarse)
    assert "not determined" in why and chosen == coarse.interval[0]
    # the softest the data allow: a motion just under one count at the sine's amplitude
    assert chosen == pytest.approx(0.14 / (math.pi / 4096) + 0.63 * (2 * math.pi) ** 2)


def test_the_staircase_dwell_adapts_to_the_encoder() -> None:
    fine = staircase_plan(load_config(None, ["encoder.counts_per_rev=1048576"]))
    coarse = staircase_plan(load_config(None, ["encoder.counts_per_rev=4096"]))
    assert fine[0] == coarse[0]  # the same levels
    assert coarse[1][0] > 4 * fine[1][0]  # the slowest waits longer for its counts
    assert coarse[1][-1] == fine[1][-1]  # the fastest has its counts in the minimum dwell


def test_the_fastest_levels_which_draw_sigma2_s_line_are_averaged_longest() -> None:
    """The FAST_LEVELS fastest speeds each way (the Coulomb + viscous line, σ2's slope) wait
    fast_dwell_s; the others min_dwell_s, where their counts come soon enough."""
    config = load_config(None, ["encoder.counts_per_rev=1048576", "identify.fast_dwell_s=9"])
    ident = config.identify
    levels, dwell = staircase_plan(config)
    speeds = sorted({abs(v) for v in levels})
    fast = set(speeds[-fit.FAST_LEVELS :])
    assert max(speeds) == pytest.approx(ident.v_max)
    for v, d in zip(levels, dwell, strict=True):
        least = 9.0 if abs(v) in fast else ident.min_dwell_s
        assert d == pytest.approx(ident.settle_s + least), v
    # a fast dwell under the minimum leaves the minimum
    short = staircase_plan(load_config(None, ["identify.fast_dwell_s=0.5"]))
    assert min(short[1]) == pytest.approx(ident.settle_s + ident.min_dwell_s)


def test_the_slowest_levels_of_a_coarse_encoder_wait_at_most_max_dwell() -> None:
    coarse = load_config(None, ["encoder.counts_per_rev=1024"])
    _, dwell = staircase_plan(coarse)
    ident = coarse.identify
    # 40 counts at 0.002 rad/s on 1 024 counts would take 123 s
    assert 40 * 2 * math.pi / 1024 / ident.v_min > 100.0
    assert dwell[0] == pytest.approx(ident.settle_s + ident.max_dwell_s)
    assert plan(coarse)  # inside identify.max_total_s with the default limits


def test_a_breakaway_ramp_ends_its_run_once_the_load_has_slid_and_coasted(
    tmp_path: Path,
) -> None:
    """The paper's Fs 0.33 at 0.05 a second after a 0.5 s hold: the load slides a little after
    6.6 s (the contact creeps before Fs), the ramp stops at 0.05 rad/s, and the run ends
    coast_s later instead of at its planned minute."""
    ramp = {"rate": 0.05, "direction": -1.0, "stop_velocity": 0.05, "hold_s": 0.5}
    sets = [
        "duration_s=60",
        "reference.kind=constant",
        "reference.value=0",
        "controller.kind=rtctl.core.excitations:CommandRamp",
        f"controller.params={json.dumps({**ramp, 'coast_s': 1.0})}",
        "observer.kind=none",
        "log.can_frames=false",
    ]
    result = execute(load_config(None, sets), tmp_path / "ramp.mcap", record=False)
    assert result.stats.stop_reason == "completed" and not result.stats.safe_stop
    # under Fs it cannot slide (7.1 s), nor long after (the ramp then outruns friction)
    assert 0.5 + 0.33 / 0.05 + 1.0 < result.simulated_s < 0.5 + 0.33 / 0.05 + 1.0 + 3.0
    excitation = CommandRamp({**ramp, "coast_s": 1.0})
    assert excitation.update(0.0, 0.0, 0.01) == 0.0 and not excitation.finished()
    excitation.update(0.0, -0.06, 0.01)  # the load slides: stopped at t = 0.02 s
    excitation.update(0.0, 0.0, 0.99)
    assert not excitation.finished()
    excitation.update(0.0, 0.0, 0.02)
    assert excitation.finished()
    assert not CommandRamp(ramp).finished()  # no coast_s: the run's duration ends it


def test_a_soft_contact_s_ramp_is_traced_from_where_it_reaches_its_share_of_fc(
    tmp_path: Path,
) -> None:
    """σ0 300 at 65 536 counts: presliding alone carries the load past 12 counts before the
    ramp reaches 0.9·Fc, so the trace counts its travel from there, not from the run's start
    (from which the fit had no samples at all)."""
    from rtctl.offline.identify_breakaway import BreakawayTrace

    q = 2.0 * math.pi / 65536
    ramp = {"rate": 0.05, "direction": 1.0, "stop_velocity": 0.05, "hold_s": 0.5}
    sets = [
        "duration_s=20",
        "reference.kind=constant",
        "reference.value=0",
        "controller.kind=rtctl.core.excitations:CommandRamp",
        f"controller.params={json.dumps({**ramp, 'coast_s': 0.5})}",
        "observer.kind=none",
        "log.can_frames=false",
        "encoder.counts_per_rev=65536",
        "sim.friction.sigma0=300",
    ]
    config = load_config(None, sets)
    fc = config.sim.friction.fc
    execute(config, tmp_path / "ramp.mcap")
    control, _ = fit.read_columns(tmp_path / "ramp.mcap")
    moved = np.round(control["position"] / q)
    assert moved[np.flatnonzero(control["u"] > 0.9 * fc)[0]] > 12  # before the trace starts
    trace = BreakawayTrace.load(tmp_path / "ramp.mcap", q, fc, 0.9, 12)
    assert trace.u[0] > 0.9 * fc and trace.edge_times.size == 12
    assert np.all(np.diff(trace.edge_times) > 0)


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (["identify.v_max=60"], "identify.v_max: expected a staircase inside safety.max_velocity"),
        (["identify.max_total_s=30"], "identify.max_total_s: expected at least the plan's"),
        (["safety.position_window=[-0.1, 0.1]"], "stays inside safety.position_window"),
    ],
)
def test_a_plan_beyond_the_limits_stops_before_anything_moves(
    overrides: list[str], message: str
) -> None:
    with pytest.raises(ConfigError, match=message):
        plan(load_config(None, overrides))


def test_a_fault_mid_experiment_is_a_safe_stop_that_keeps_the_data(tmp_path: Path) -> None:
    config = load_config(None, ["sim.faults.amplifier_fault_at_s=5.0"])
    with pytest.raises(IdentifyError, match="experiment staircase stopped: amplifier fault"):
        identify(config, "lugre", tmp_path, say=lambda line: None)
    assert (tmp_path / "staircase.mcap").stat().st_size > 10_000


def assert_static_within_targets(s: fit.StaticFit, truth: dict[str, float]) -> None:
    """The tolerances identification is held to: Fc, Fs, σ2 within 3 % of the truth, vs within
    15 %."""
    for name in ("fc", "fs", "sigma2"):
        assert getattr(s, name) == pytest.approx(truth[name], rel=0.03), name
    assert s.vs == pytest.approx(truth["vs"], rel=0.15)


@pytest.mark.heavy
def test_a_rig_unlike_the_paper_is_identified_within_the_targets(tmp_path: Path) -> None:
    """Truth not tuned on: every static parameter moved from the paper's, at 65 536 counts
    with the model estimator; the fragment loads as a config layer."""
    truth = {"fs": 0.42, "fc": 0.3, "vs": 0.016, "sigma2": 0.025, "sigma0": 1500.0}
    sets = [f"sim.friction.{k}={v}" for k, v in truth.items()]
    sets += ["encoder.counts_per_rev=65536", "encoder.velocity_source=model"]
    config = load_config(None, sets)
    result = identify(config, "lugre", tmp_path, say=lambda line: None)
    s = result.static
    assert_static_within_targets(s, truth)
    assert result.written["sigma0"] == pytest.approx(truth["sigma0"], rel=0.35)
    assert result.rig_seconds <= 600.0
    out = tmp_path / "identified.yaml"
    out.write_text(fragment(config, result))
    assert yaml.safe_load(out.read_text())["observer"]["kind"] == "lugre"
    layered = load_config([out], sets)
    assert layered.observer.model.fs == pytest.approx(s.fs)
    assert "95 % intervals" in out.read_text()
    # a value is named uncertain exactly where its interval reaches beyond what it is held to
    for name in fit.NAMES:
        wide = beyond(name, getattr(s, name), s.interval[name])
        assert (name in result.uncertain) == wide, name
    assert ("UNCERTAIN" in out.read_text()) == bool(result.uncertain)
    # what it says not determined is among the uncertain, exactly those reaching beyond twice
    for name in fit.NAMES:
        share = max(reach(getattr(s, name), s.interval[name]))
        assert (name in result.undetermined) == (share > 2.0 * PRECISION[name]), name
    assert set(result.undetermined) <= set(result.uncertain)


@pytest.mark.heavy
def test_a_coarse_encoder_takes_fs_from_the_breakaway_trajectories(tmp_path: Path) -> None:
    """4 096 counts: the staircase cannot hold the slow levels on counts alone, so Fs, vs
    and σ0 come from fitting simulated breakaway ramps to the recorded count edges' times.
    This truth is the hardest of the four the README lists (vs 11 % off there)."""
    truth = {"fs": 0.36, "fc": 0.25, "vs": 0.012, "sigma2": 0.02, "sigma0": 800.0}
    sets = [f"sim.friction.{k}={v}" for k, v in truth.items()]
    sets += ["encoder.counts_per_rev=4096", "encoder.velocity_source=model"]
    result = identify(load_config(None, sets), "lugre", tmp_path, say=lambda line: None)
    s = result.static
    assert_static_within_targets(s, truth)
    assert result.written["sigma0"] == pytest.approx(truth["sigma0"], rel=0.35)
    assert "breakaway trajectories" in result.notes["fs"]
    assert "breakaway trajectories" in result.notes["sigma0"]
    assert result.presliding.counts_peak_to_peak == 0  # inside one count: σ0 not from it
    assert result.decision is not None and result.decision.determined
    for name in ("fs", "vs", "fc", "sigma2"):  # the 95 % intervals say how sure: truth inside
        lo, hi = s.interval[name]
        assert lo <= truth[name] <= hi, (name, lo, hi)
    # the observer check tried every value with an interval at its ends, inside them
    check = result.observer_check
    assert check is not None and {"fc", "fs", "vs", "sigma2"} <= set(check.ratio)
    for name in set(check.at) & set(s.interval):
        lo, hi = s.interval[name]
        assert lo <= check.at[name] <= hi, name
    for name in check.beyond("lugre"):  # and each beyond the target is named, and why
        assert "the observer tracks" in result.uncertain[name]
    assert "observer check" in fragment(load_config(None, sets), result)


@pytest.mark.heavy
def test_a_coarse_encoder_identifies_a_gms_contact_from_its_breakaway_edges(
    tmp_path: Path,
) -> None:
    """4 096 counts, a GMS plant whose presliding spans counts before it slides, so the
    first count of a ramp is no breakaway; the GMS contact is simulated and fitted to the
    edges' times instead. Its elements are stiff enough that the sine stays inside a count:
    only bounded from below, the stiffness trades against vs along the edges (here vs came
    out 20 % high, the stiffness 47 %). Fc, Fs and σ2 within their targets; vs and the
    stiffness inside their intervals, and vs within 15 % or named uncertain."""
    truth = {"fs": 0.42, "fc": 0.3, "vs": 0.016, "sigma2": 0.025}
    sets = [f"sim.friction.{k}={v}" for k, v in truth.items()]
    sets += ["sim.friction.kind=gms", "sim.friction.gms.stiffness=40", "observer.kind=gms"]
    sets += ["encoder.counts_per_rev=4096", "encoder.velocity_source=model"]
    result = identify(load_config(None, sets), "gms", tmp_path, say=lambda line: None)
    s = result.static
    for name in ("fc", "fs", "sigma2"):
        assert getattr(s, name) == pytest.approx(truth[name], rel=0.03), name
    lo, hi = s.interval["vs"]
    assert lo <= truth["vs"] <= hi
    assert s.vs == pytest.approx(truth["vs"], rel=0.15) or "vs" in result.uncertain
    assert "breakaway trajectories" in result.notes["fs"]
    assert not result.presliding.determined
    found = re.search(r"95 % \[([0-9.e+-]+), ([0-9.e+-]+)\]", result.notes["gms.stiffness"])
    assert found is not None, result.notes["gms.stiffness"]
    assert float(found[1]) <= 40.0 <= float(found[2])
    assert "gms.attraction" in result.contact_interval  # the ramps fitted it


def test_sides_are_written_apart_only_beyond_their_intervals_and_two_percent() -> None:
    def side(fc: float, fs: float, half: float) -> directions.Side:
        interval = {"fc": (fc - half, fc + half), "fs": (fs - half, fs + half)}
        return directions.Side(fc, fs, interval, {"fc": "", "fs": ""})

    apart = {"positive": side(0.30, 0.40, 0.001), "negative": side(0.27, 0.40, 0.001)}
    assert directions.differing(apart) == ("fc",)
    overlapping = {"positive": side(0.30, 0.40, 0.02), "negative": side(0.27, 0.40, 0.02)}
    assert directions.differing(overlapping) == ()
    close = {"positive": side(0.300, 0.40, 0.0001), "negative": side(0.297, 0.40, 0.0001)}
    assert directions.differing(close) == ()  # disjoint, but 1 % apart
    assert directions.differing({"positive": apart["positive"]}) == ()


def test_ramps_hold_their_own_side_s_fc_where_its_interval_and_the_other_s_are_disjoint() -> None:
    """An asymmetric contact (seed 2058's: Fc 0.147 one way, 0.165 the other) widens the
    pooled fit's Fc interval past the sides' difference; each side's own Fc, with the pooled
    Fs, vs and δ held, is sure to a fraction of it, and each ramp is held at its own."""
    from rtctl.app.identify import _ramps_fc

    rng = np.random.default_rng(3)
    truth = {
        1.0: np.array([0.147, 0.233, 0.0146, 0.0069]),
        -1.0: np.array([0.165, 0.267, 0.0146, 0.0069]),
    }
    levels = [
        fit.Level(
            s * v,
            s * v,
            s * float(fit.static_curve(truth[s], np.array([v]))[0])
            + 0.0005 * rng.standard_normal(),
            100,
            5.0,
        )
        for v in np.geomspace(0.005, 1.0, 8)
        for s in (1.0, -1.0)
    ]
    pooled = fit.fit_static(levels, 0.0, shape=True)
    lo, hi = pooled.interval["fc"]
    assert hi - lo > 0.165 - 0.147  # the pooled interval alone would not tell the sides apart
    held = _ramps_fc(levels, 0.0, 2.0 * math.pi / 4096, pooled)
    assert held["breakaway+"] == pytest.approx(0.147, rel=0.01)
    assert held["breakaway-"] == pytest.approx(0.165, rel=0.01)
    symmetric = [
        dataclasses.replace(lv, command=abs(lv.command) * math.copysign(1.0, lv.target))
        for lv in levels
        if lv.target > 0
    ]
    mirrored = symmetric + [
        dataclasses.replace(lv, target=-lv.target, velocity=-lv.velocity, command=-lv.command)
        for lv in symmetric
    ]
    assert (
        _ramps_fc(mirrored, 0.0, 2.0 * math.pi / 4096, fit.fit_static(mirrored, 0.0, shape=True))
        == {}
    )


def test_ramps_split_by_direction_pin_fs_as_their_less_sure_ramp_does() -> None:
    """Seed 2059's contact of Fs 0.426 one way and 0.451 the other: the staircase, split,
    pins each side's Fs to ±3.1 % (2.8 % low both ways), each ramp its own to ±0.5 %, their
    pooled interval ±3.3 % (it spans both sides). Judged as the staircase is, by each
    direction's interval, the ramps are the sharper and are written; pooled, they were not."""
    from rtctl.app.identify_evidence import breakaway_evidence
    from rtctl.offline.identify_breakaway import BreakawayFit
    from rtctl.offline.identify_decide import PathChoice, PathEvidence, decide

    def ramp(fs: float) -> BreakawayFit:
        return BreakawayFit(
            fs, 0.034, 1000.0, 100, {"fs": (0.995 * fs, 1.005 * fs), "vs": (0.03, 0.038)}
        )

    ramps = {"breakaway+": ramp(0.4262), "breakaway-": ramp(0.4507)}
    curve = fit.fit_static(_levels(np.array([0.264, 0.4385, 0.034, 0.0337]), 2.0, 0.0, 1), 0.0)
    config = load_config(None, [])
    split = breakaway_evidence(config, curve, [], 0.0, ramps, dict.fromkeys(ramps, curve), {}, {})
    pooled = breakaway_evidence(config, curve, [], 0.0, ramps, None, {}, {})
    assert split.fs == pooled.fs == pytest.approx(0.43845)
    assert split.interval["fs"] == pooled.interval["fs"] == (0.995 * 0.4262, 1.005 * 0.4507)
    assert split.pins_fs_to() == pytest.approx(0.005)
    assert pooled.pins_fs_to() == pytest.approx(0.0329, abs=1e-4)
    stair = PathEvidence(
        "staircase",
        0.4263,
        0.0349,
        0.264,
        {"fs": (0.38, 1.14), "vs": (0.005, 0.046)},
        cross=0.6,
        scale=1.0,
        fs_share=0.0307,
    )
    preferred = PathChoice("staircase", 3, "the staircase pins Fs and vs down")
    assert decide(preferred, {"staircase": stair, "breakaway": split}).path == "breakaway"
    assert decide(preferred, {"staircase": stair, "breakaway": pooled}).path == "staircase"


def test_a_direction_s_loose_fs_takes_its_ramp_s_where_pinned_else_the_pooled_flagged() -> None:
    from rtctl.offline.identify_breakaway import BreakawayFit

    loose = directions.Side(
        0.29, 1.72, {"fc": (0.289, 0.291), "fs": (-776.0, 780.0)}, {"fc": "", "fs": ""}
    )
    pinned = directions.Side(0.29, 0.49, {"fc": (0.289, 0.291), "fs": (0.48, 0.50)}, loose.how)
    assert directions._pinned_or_not(pinned, None, "breakaway-", 0.43) == pinned
    ramp = BreakawayFit(0.495, 0.01, 700.0, 100, {"fs": (0.49, 0.50)})
    by_ramp = directions._pinned_or_not(loose, ramp, "breakaway-", 0.43)
    assert (by_ramp.fs, by_ramp.interval["fs"]) == (0.495, (0.49, 0.50))
    assert "breakaway- ramp" in by_ramp.how["fs"]
    unsure = BreakawayFit(0.33, 0.05, 700.0, 100, {"fs": (-math.inf, math.inf)})
    pooled = directions._pinned_or_not(loose, unsure, "breakaway-", 0.43)
    assert pooled.fs == 0.43 and pooled.interval["fs"] == (0.29, 780.0)
    assert pooled.how["fs"].startswith("NOT DETERMINED") and pooled.fc == 0.29


def test_no_side_takes_its_fs_from_a_ramp_whose_path_the_other_experiments_rejected() -> None:
    """Seed 2059's GMS contact at 65 536 counts: the staircase path taken, the ramps'
    rejected; the negative side's levels leave its Fs loose, and its ramp's Fs (0.305,
    pinned to ±1 %, the truth 0.390) is not written: the pooled curve's, not determined."""
    from rtctl.offline.identify_breakaway import BreakawayFit
    from rtctl.offline.identify_decide import Decision

    def curve(fc: float, fs: tuple[float, float]) -> fit.StaticFit:
        interval = {"fc": (fc - 0.001, fc + 0.001), "fs": fs}
        return fit.StaticFit(fc, sum(fs) / 2.0, 0.0044, 0.0097, interval, 0.0, 0.0, 10)

    whole = {"positive": curve(0.2054, (0.3885, 0.3905)), "negative": curve(0.2287, (-1e4, 1e4))}
    ramp = BreakawayFit(0.3053, 0.37, 20.0, 100, {"fs": (0.3023, 0.3084)})
    staircase = Decision("staircase", 0.3895, 0.0045, {"fs": (0.3885, 0.3905)}, True, ())
    args = ([], 0.0, 2.0 * math.pi / 65536, staircase, {"breakaway-": ramp}, 2.0, whole, 0.3895)
    trusted = directions.sides(*args)["negative"]
    assert trusted.fs == 0.3053 and "breakaway- ramp" in trusted.how["fs"]
    rejected = directions.sides(*args, ramps_rejected=True)["negative"]
    assert rejected.fs == 0.3895 and rejected.how["fs"].startswith("NOT DETERMINED")
    lo, hi = rejected.interval["fs"]
    assert lo <= 0.390 <= hi  # the truth inside what is written
    assert directions.sides(*args, ramps_rejected=True)["positive"].fs == pytest.approx(0.3895)


def test_a_direction_whose_ramp_did_not_move_is_not_determined_on_the_breakaway_path() -> None:
    """The negative ramp moved too few counts to fit; its levels' own Fs (at Fc, ±0.7 %: no
    level resolved near vs) is not written as if pinned. Its Fs is the decision's, said to
    be not determined, the interval from its Fc up to the decision's upper end; the side
    whose ramp was fitted keeps that ramp's Fs."""
    from rtctl.offline.identify_breakaway import BreakawayFit
    from rtctl.offline.identify_decide import Decision

    def level(target: float, command: float) -> fit.Level:
        return fit.Level(target, target, command, int(2000 * abs(target)), 2.0)

    levels = [level(v, 0.3 + 0.02 * v) for v in (0.1, 0.2, 0.4, 0.8, 1.6)]
    levels += [level(-v, -(0.37 + 0.02 * v)) for v in (0.1, 0.2, 0.4, 0.8, 1.6)]
    whole = {}
    for name, (_, sign) in directions.DIRECTIONS.items():
        levels_fit = fit.fit_static(directions.mirrored(levels, sign), 0.0)
        at_fc = (0.993 * levels_fit.fc, 1.007 * levels_fit.fc)  # Fs put at Fc, tightly
        whole[name] = dataclasses.replace(
            levels_fit, fs=levels_fit.fc, interval={**levels_fit.interval, "fs": at_fc}
        )
    ramp = BreakawayFit(0.516, 0.013, 1000.0, 100, {"fs": (0.508, 0.526)})
    bounds = {"fs": (0.508, 0.526), "vs": (0.01, 0.02)}
    decision = Decision("breakaway", 0.516, 0.013, bounds, True, ())
    found = directions.sides(levels, 0.0, 1e-3, decision, {"breakaway+": ramp}, 2.0, whole, 0.43)
    negative, positive = found["negative"], found["positive"]
    assert (
        negative.how["fs"].startswith("NOT DETERMINED") and "breakaway- ramp" in negative.how["fs"]
    )
    assert negative.fs == 0.516 and negative.interval["fs"][1] == 0.526
    assert negative.interval["fs"][0] <= negative.fc < 0.38
    assert (positive.fs, positive.interval["fs"]) == (0.516, (0.508, 0.526))


@pytest.mark.heavy
def test_a_lugre_fit_follows_the_damping_ratio_s_valley_to_vs(tmp_path: Path) -> None:
    """4 096 counts, a well-damped contact (bristle damping ratio 0.83): the edges trade the
    ratio against vs along a narrow valley. Held at 0.25 and then freed, the fit stopped
    with vs 19 % low and the edges missed by 3.7 ms; along the ratio's profile it finds the
    valley's floor, vs within 5 %, and the edges threaded to a cycle; the ratio it chose
    (what the written σ1 is got from) is the truth's, and the ratios the edges allow hold it."""
    from rtctl.core.plant_model import plant_parameters
    from rtctl.offline.identify_breakaway import fit_breakaway

    truth = {"fs": 0.555, "fc": 0.311, "vs": 0.02, "sigma0": 720.0, "sigma1": 35.2}
    truth["sigma2"] = 0.0057
    sets = [f"sim.friction.{k}={v}" for k, v in truth.items()]
    config = load_config(None, [*sets, "encoder.counts_per_rev=4096"])
    ramp = plan(config)[1]
    path = tmp_path / "ramp.mcap"
    execute(ramp.config, path)
    q = 2.0 * math.pi / 4096
    found = fit_breakaway(path, q, truth["fc"], truth["sigma2"], plant_parameters(config.plant))
    assert found.converged and found.rms < config.period_s
    assert found.vs == pytest.approx(truth["vs"], rel=0.05)
    assert found.fs == pytest.approx(truth["fs"], rel=0.002)
    for name in ("fs", "vs"):
        lo, hi = found.interval[name]
        assert lo <= truth[name] <= hi, (name, lo, hi)
    zeta = truth["sigma1"] / (2.0 * math.sqrt(truth["sigma0"] * 0.63))  # 0.83
    assert found.damping_ratio == pytest.approx(zeta, rel=0.15)
    lo, hi = found.interval["damping_ratio"]
    assert lo <= zeta <= hi and (lo, hi) != (0.1, 1.0)


def test_a_shape_the_levels_could_not_fit_is_written_with_every_plausible_one() -> None:
    """Five levels slid: too few to fit δ free. δ is held at the paper's 2 and its interval
    written is every plausible exponent, not the point [2, 2] (a truth's δ 3.4 then lay
    outside an interval of no width); a free fit's interval is kept as it is."""
    from rtctl.app.identify import with_shape_interval

    truth = np.array([0.3, 0.42, 0.016, 0.025])

    def level(v: float) -> fit.Level:
        return fit.Level(v, v, float(fit.static_curve(truth, np.array([v]), 3.4)[0]), 100, 5.0)

    few = fit.fit_static([level(v) for v in (0.004, 0.01, 0.03, 0.1, 0.5)], 0.0, shape=True)
    assert "stribeck_exponent" not in few.interval and few.exponent == 2.0
    written = with_shape_interval(few)
    assert written.interval["stribeck_exponent"] == fit.PLAUSIBLE_SHAPES
    assert {k: v for k, v in written.interval.items() if k != "stribeck_exponent"} == few.interval
    many = fit.fit_static([level(v) for v in np.geomspace(0.002, 1.0, 12)], 0.0, shape=True)
    assert "stribeck_exponent" in many.interval
    assert with_shape_interval(many).interval == many.interval


def test_parameter_sds_are_the_covariance_s_and_unbounded_where_the_data_are_blind() -> None:
    """A line fit's standard deviations are the textbook s²·(JᵀJ)⁻¹'s; a column of zeros, or
    two columns the same to rounding (where inverting JᵀJ gave a variance of zero or less,
    and so a point interval), leave those parameters unbounded and the rest as without them."""
    t = np.linspace(0.0, 1.0, 20)
    line = np.column_stack([np.ones_like(t), t])
    expected = np.sqrt(np.diag(np.linalg.inv(line.T @ line)) * 0.04)
    assert fit.parameter_sd(line, 0.04) == pytest.approx(expected, rel=1e-9)
    with_zero = np.column_stack([line, np.zeros_like(t)])
    sd = fit.parameter_sd(with_zero, 0.04)
    assert sd[:2] == pytest.approx(expected, rel=1e-9) and math.isinf(sd[2])
    twin = np.column_stack([line, t * (1.0 + 1e-13)])
    sd = fit.parameter_sd(twin, 0.04)
    assert math.isfinite(sd[0]) and math.isinf(sd[1]) and math.isinf(sd[2])
    assert math.isinf(fit.parameter_sd(np.full((5, 2), math.nan), 1.0)[0])


def test_a_direction_s_fs_is_no_surer_than_the_paths_when_they_contradict() -> None:
    """Not determined: each direction's Fs interval spans the paths' (the decision's), its
    note says so once; Fc is as it was. Sides that differed on a tight Fs no longer do."""
    tight = {"fc": (0.299, 0.301), "fs": (0.309, 0.311)}
    other = {"fc": (0.299, 0.301), "fs": (0.499, 0.501)}
    found = {
        "positive": directions.Side(0.3, 0.31, tight, {"fc": "a", "fs": "fitted"}),
        "negative": directions.Side(0.3, 0.50, other, {"fc": "b", "fs": "NOT DETERMINED (x)"}),
    }
    assert directions.differing(found) == ("fs",)
    widened = directions.undetermined(found, (0.28, 0.62))
    assert widened["positive"].interval == {"fc": tight["fc"], "fs": (0.28, 0.62)}
    assert widened["negative"].interval["fs"] == (0.28, 0.62)
    assert (
        widened["positive"].how["fs"].startswith("NOT DETERMINED")
        and "fitted" in (widened["positive"].how["fs"])
    )
    assert widened["negative"].how["fs"] == "NOT DETERMINED (x)"
    assert (widened["positive"].fs, widened["positive"].fc) == (0.31, 0.3)
    assert directions.differing(widened) == ()
