"""The sliding sine (rtctl.offline.identify_slide, rtctl.app.identify_attraction): the
experiment as planned, the fit's grid, intervals and edges on a command of known form, and,
end to end, a GMS contact's attraction from the simulated rig."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

from rtctl.app import identify as identify_module
from rtctl.app.identify import Observations, identify
from rtctl.app.identify_attraction import (
    RESOLVED_SPAN,
    fit_sliding,
    resolved,
    sharper,
    unresolved_below,
)
from rtctl.app.identify_plan import (
    SLIDE_SPEEDS,
    SLIDE_SWING,
    SLIDES,
    plan,
    slide_experiment,
    slide_seconds,
)
from rtctl.app.run import execute
from rtctl.config import load_config
from rtctl.config.schema import to_plain
from rtctl.errors import ConfigError
from rtctl.offline.identify_fit import StaticFit
from rtctl.offline.identify_slide import (
    ATTRACTION_POINTS,
    ATTRACTION_RANGE,
    BINS,
    MODEL_FACTOR,
    VS_POINTS,
    VS_RANGE,
    VS_STEP,
    SlideFit,
    fit_slide,
    vs_grid,
)

PHASE = np.arange(BINS) / BINS


def lagging(vs: float, attraction: float) -> np.ndarray:
    """A folded command of the sliding sine's form: a loop whose depth is set by vs and whose
    phase lags by a first-order lag of time constant 0.002/attraction at 1 Hz."""
    lag = math.atan(2.0 * math.pi * 0.002 / attraction)
    return 0.3 + (0.05 * vs / 0.02) * np.sin(2.0 * math.pi * PHASE - lag)


@pytest.mark.parametrize("interval", [(0.01, 0.012), (0.001, 0.5), (0.02, 0.02)])
def test_the_vs_grid_spans_its_interval_inside_the_range_at_most_a_step_apart(
    interval: tuple[float, float],
) -> None:
    grid = vs_grid(interval)
    lo = min(max(interval[0], VS_RANGE[0]), VS_RANGE[1])
    hi = max(min(interval[1], VS_RANGE[1]), lo)
    assert grid[0] == pytest.approx(lo) and grid[-1] == pytest.approx(hi)
    assert VS_POINTS[0] <= grid.size <= VS_POINTS[1]
    if grid.size < VS_POINTS[1]:  # as many as the step needs, where that is within the cap
        assert np.all(grid[1:] / grid[:-1] <= VS_STEP * (1 + 1e-12))


def test_a_command_of_known_form_gives_back_its_vs_and_attraction_inside_their_intervals() -> None:
    truth_vs, truth_c = 0.017, 0.021  # between grid points of both
    rng = np.random.default_rng(5)
    measured = lagging(truth_vs, truth_c) + 1e-4 * rng.standard_normal(BINS)
    calls: list[tuple[float, float]] = []

    def simulate(vs: float, attraction: float) -> np.ndarray:
        calls.append((vs, attraction))
        return lagging(vs, attraction)

    found = fit_slide(measured, simulate, (0.008, 0.04), start=0.06)
    assert found.vs == pytest.approx(truth_vs, rel=0.02)
    assert found.attraction == pytest.approx(truth_c, rel=0.05)
    for name, truth in (("vs", truth_vs), ("attraction", truth_c)):
        lo, hi = found.interval[name]
        assert lo < truth < hi
        assert hi / lo >= MODEL_FACTOR**2  # never narrower than the model's factor
    assert found.on_edge == ()
    assert found.simulations == len(calls) == len(set(calls))  # each candidate once
    assert all(0.008 * (1 - 1e-9) <= vs <= 0.04 * (1 + 1e-9) for vs, _ in calls)
    assert all(ATTRACTION_RANGE[0] * (1 - 1e-9) <= c <= ATTRACTION_RANGE[1] for _, c in calls)
    speeds = vs_grid((0.008, 0.04))
    grid = np.geomspace(*ATTRACTION_RANGE, ATTRACTION_POINTS)
    nearest = grid[np.argmin(np.abs(np.log(grid / 0.06)))]
    # a line along vs at the grid's attraction nearest the start, first ...
    assert [c for _, c in calls[: speeds.size]] == pytest.approx([nearest] * speeds.size)
    # ... then beyond the lines, but fewer than the whole grid
    assert speeds.size + ATTRACTION_POINTS < found.simulations < speeds.size * ATTRACTION_POINTS


def test_a_truth_beyond_the_range_searched_is_named_at_its_edge_with_a_wide_interval() -> None:
    measured = lagging(0.02, 0.3)  # an attraction three times the range's end

    found = fit_slide(measured, lagging, (0.01, 0.04))
    assert "attraction" in found.on_edge
    assert found.attraction == pytest.approx(ATTRACTION_RANGE[1])
    assert found.interval["attraction"][1] > ATTRACTION_RANGE[1]


def test_a_noisy_command_widens_the_intervals_it_cannot_tell_apart() -> None:
    rng = np.random.default_rng(8)
    clean = lagging(0.02, 0.02)
    quiet = fit_slide(clean + 1e-4 * rng.standard_normal(BINS), lagging, (0.008, 0.04))
    loud = fit_slide(clean + 2e-2 * rng.standard_normal(BINS), lagging, (0.008, 0.04))
    for name in ("vs", "attraction"):
        (qlo, qhi), (llo, lhi) = quiet.interval[name], loud.interval[name]
        assert lhi / llo > qhi / qlo


def test_the_slide_s_vs_is_taken_only_where_its_interval_is_narrower_and_not_at_an_edge() -> None:
    fit = SlideFit(0.02, 0.02, {"vs": (0.015, 0.027), "attraction": (0.01, 0.04)}, 1e-3, (), 40)
    assert sharper(fit, (0.005, 0.05))
    assert not sharper(fit, (0.019, 0.021))
    assert sharper(fit, (math.nan, math.nan))  # a written vs with no interval
    edge = SlideFit(0.02, 0.02, fit.interval, 1e-3, ("vs",), 40)
    assert not sharper(edge, (0.005, 0.05))


def test_the_sliding_sine_runs_only_where_a_period_moves_enough_counts() -> None:
    coarse = load_config(None, ["encoder.counts_per_rev=4096"])
    assert slide_experiment(coarse, 0.04) is None  # 26 counts a period at the fastest centre
    fine = load_config(None, ["encoder.counts_per_rev=65536"])
    for vs, centre in ((0.001, SLIDE_SPEEDS[0]), (0.013, 0.013), (0.2, SLIDE_SPEEDS[1])):
        experiment = slide_experiment(fine, vs)
        assert experiment is not None
        reference = experiment.config.reference
        assert reference.kind == "sine"
        assert reference.value == pytest.approx(centre)
        assert reference.amplitude == pytest.approx(SLIDE_SWING * centre)
        assert reference.value - reference.amplitude > 0.0  # it never reverses
        assert experiment.config.duration_s == pytest.approx(slide_seconds(fine.identify))
        assert experiment.config.controller.kind == "pi"
        assert experiment.config.observer.kind == "none"


def test_a_sliding_sine_that_would_leave_the_position_window_stops_the_plan() -> None:
    sets = ["identify.v_max=0.03", "safety.position_window=[-0.3, 0.3]"]
    with pytest.raises(ConfigError, match=r"identify\.slide_periods: expected a sliding sine"):
        plan(load_config(None, sets))
    plan(load_config(None, [*sets, "identify.slide_periods=2"]))  # 0.18 rad: inside


@pytest.mark.parametrize(
    ("override", "expected"),
    [
        ("identify.slide_frequency_hz=0", "identify.slide_frequency_hz: expected"),
        ("identify.slide_periods=1", "identify.slide_periods: expected an integer >= 2"),
        ("identify.slide_periods=2.5", "identify.slide_periods: expected an integer"),
        ("identify.slide_counts=0", "identify.slide_counts: expected an integer >= 1"),
    ],
)
def test_a_bad_sliding_sine_setting_stops_before_anything_moves(
    override: str, expected: str
) -> None:
    with pytest.raises(ConfigError, match=re.escape(expected)):
        load_config(None, [override])


GMS_RIG = [
    "sim.friction.kind=gms",
    "sim.friction.fs=0.3",
    "sim.friction.fc=0.24",
    "sim.friction.vs=0.02",
    "sim.friction.sigma2=0.02",
    "sim.friction.gms.stiffness=40",
    "sim.friction.gms.attraction=0.012",
    "encoder.counts_per_rev=65536",
    "encoder.velocity_source=pll",
    "observer.kind=gms",
]


@pytest.mark.heavy
def test_the_simulated_rig_s_sliding_sine_gives_back_its_attraction(tmp_path: Path) -> None:
    """The rig's friction known but for the attraction (written at the default 0.025, twice
    the truth's): the sine's command, against the rig as identified simulated under it, puts
    it within a grid step and inside an interval narrower than a factor 2 either way."""
    config = load_config(None, GMS_RIG)
    experiment = slide_experiment(config, 0.02)
    assert experiment is not None
    execute(experiment.config, tmp_path / "sliding.mcap")
    written = to_plain(config.sim.friction)
    written["gms"] = {**written["gms"], "attraction": 0.025}
    found = fit_sliding(experiment, tmp_path / "sliding.mcap", written, (0.02, 0.02))
    assert found.attraction == pytest.approx(0.012, rel=0.2)
    lo, hi = found.interval["attraction"]
    assert lo < 0.012 < hi and hi / lo < 4.0
    assert found.vs == pytest.approx(0.02)  # held: its interval one value


@pytest.mark.heavy
def test_identify_writes_a_fine_encoder_s_gms_attraction_from_the_sliding_sine(
    tmp_path: Path,
) -> None:
    result = identify(load_config(None, GMS_RIG), "gms", tmp_path, say=lambda line: None)
    assert "sliding sine" in result.notes["gms.attraction"]
    assert any(e["name"] == "sliding" for e in result.experiments)
    lo, hi = result.contact_interval["gms.attraction"]
    assert lo < 0.012 < hi
    assert result.written["gms"]["attraction"] == pytest.approx(0.012, rel=0.25)
    assert result.static.vs == pytest.approx(0.02, rel=0.15)
    assert "resolves no smaller vs" not in result.notes["vs"]  # swept 0.01-0.03: resolved


def test_a_vs_below_what_the_sine_s_slowest_speed_resolves_has_its_interval_reach_down() -> None:
    fit = SlideFit(0.02, 0.0092, {"vs": (0.0061, 0.014), "attraction": (0.01, 0.04)}, 1e-3, (), 40)
    swept_above = unresolved_below(fit, 0.02)  # 0.02-0.06: over twice the fitted vs
    assert swept_above.interval["vs"] == (VS_RANGE[0], 0.014)
    assert swept_above.vs == fit.vs and swept_above.interval["attraction"] == (0.01, 0.04)
    assert not resolved(fit, 0.02)
    assert resolved(fit, 0.0092 * RESOLVED_SPAN)
    assert unresolved_below(fit, 0.0092 * RESOLVED_SPAN) == fit


@pytest.mark.heavy
def test_a_sine_run_far_above_the_vs_it_fits_is_run_again_about_that_vs(tmp_path: Path) -> None:
    """The ramps' vs written seven times the truth's, its interval leaving the truth out
    (seed 2062 had one 26 times): the first sine sweeps 0.02-0.06 rad/s, where the Stribeck
    curve of a contact of vs 0.006 has fallen away, and those after, each about the vs the
    last fitted, put vs back near the truth."""
    sets = [*GMS_RIG, "sim.friction.vs=0.006"]
    config = load_config(None, sets)
    written = to_plain(config.sim.friction)
    written["vs"] = 0.04
    written["gms"] = {**written["gms"], "attraction": 0.025}
    static = StaticFit(0.24, 0.3, 0.04, 0.02, {"vs": (0.03, 0.05)}, 0.0, 0.0, 10)
    notes = {"vs": "from the breakaway trajectories"}
    observed = Observations([], {}, {}, {}, [], 0.0)
    found, _, seconds = identify_module._slide(
        config, "gms", static, written, notes, observed, tmp_path, lambda line: None
    )
    ran = [e["name"] for e in observed.done]
    assert ran[:2] == ["sliding", "sliding-2"] and len(ran) <= SLIDES
    assert seconds == pytest.approx(len(ran) * slide_seconds(config.identify), abs=0.01)
    assert found.vs == pytest.approx(0.006, rel=0.25)
    assert written["vs"] == found.vs
    assert f"the {ran[-1]} sine's" in notes["vs"]
    lo, hi = found.interval["vs"]
    assert lo <= 0.006 <= hi
