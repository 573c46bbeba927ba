"""The Stribeck exponent from the breakaway edges (rtctl.offline.breakaway_shape): the scan's
search and interval against a closed-form profile, on a simulated ramp at a coarse encoder
(where the staircase leaves δ at the paper's 2 and vs follows it 39 % off), and the static
curve refitted at the δ the ramps chose."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from rtctl.app import identify_evidence
from rtctl.app.identify import Observations, _shaped_by_ramps, identify, ramp_and_twin
from rtctl.config import load_config
from rtctl.core.plant_model import plant_parameters
from rtctl.offline import identify_fit as fit
from rtctl.offline.breakaway_shape import (
    SHAPE_GRID,
    SHAPE_MODEL_FACTOR,
    scan_shapes,
    shape_interval,
)
from rtctl.offline.identify_breakaway import BreakawayFit, fit_breakaway
from rtctl.offline.identify_fit import PLAUSIBLE_SHAPES, SHAPE


def _parabola(best: float, curvature: float) -> tuple[Any, list[float]]:
    """A refit whose cost is a parabola in log δ with its least at `best`, and the δ it was
    asked for, in order; x carries the δ it was fitted at."""
    asked: list[float] = []

    def refit(shape: float, x: np.ndarray, budget: int) -> Any:
        del x, budget
        asked.append(shape)
        cost = 1.0 + curvature * math.log(shape / best) ** 2
        return SimpleNamespace(x=np.array([shape]), cost=cost, nfev=5)

    return refit, asked


def _allows(within: float) -> Any:
    return lambda best: lambda f: f.cost - best.cost <= within


def test_the_scan_finds_a_delta_between_those_sampled_and_bounds_it_where_the_edges_reject() -> (
    None
):
    refit, asked = _parabola(1.2, curvature=10.0)
    start = refit(2.0, np.zeros(1), 0)
    scan = scan_shapes(refit, 2.0, start, _allows(0.5))
    assert scan.exponent == pytest.approx(1.2, rel=1e-9)  # the parabola's vertex, exactly
    # cost within 0.5 of the least: |log(δ/1.2)| ≤ 0.224, δ in [0.96, 1.5]; sampled, the
    # bounds reach the next δ tried beyond those standing: 0.707 and 2
    assert [d for d, _ in scan.standing] == pytest.approx([1.0, 1.2, 1.41421356])
    assert scan.interval == pytest.approx((SHAPE_GRID[1], 2.0))
    assert scan.spent == 5 * (len(asked) - 1)  # every refit but the start's


def test_the_scan_stops_past_the_valley_s_wall() -> None:
    refit, asked = _parabola(2.0, curvature=1000.0)
    scan_shapes(refit, 2.0, refit(2.0, np.zeros(1), 0), _allows(0.5))
    # up: 2.83 is 120× the least and worse than 2: nothing beyond it; down likewise
    assert sorted(asked[1:]) == pytest.approx([SHAPE_GRID[3], SHAPE_GRID[5]])


def test_the_held_delta_is_kept_where_the_edges_allow_it() -> None:
    refit, asked = _parabola(1.8, curvature=10.0)  # at 2: 0.11 worse than at 1.8
    scan = scan_shapes(refit, 2.0, refit(2.0, np.zeros(1), 0), _allows(0.5))
    assert scan.exponent == 2.0 and scan.best.x[0] == 2.0
    assert 1.8 not in asked  # no vertex refit: nothing moves
    lo, hi = scan.interval
    assert lo <= 1.8 <= hi and lo <= 2.0 <= hi


def test_a_stuck_scan_starts_again_from_the_usual_start() -> None:
    """Refits from a stuck neighbour stay stuck (cost 100); from the fresh start (x = 1)
    they find the parabola: the held δ's stuck fit is left for the one that threads."""
    asked: list[tuple[float, float]] = []

    def refit(shape: float, x: np.ndarray, budget: int) -> Any:
        asked.append((shape, float(x[0])))
        cost = 1.0 + 10.0 * math.log(shape / 3.0) ** 2 if x[0] == 1.0 else 100.0
        return SimpleNamespace(x=np.array([x[0]]), cost=cost, nfev=budget)

    stuck = SimpleNamespace(x=np.array([0.0]), cost=100.0, nfev=0)
    threads = lambda f: f.cost < 50.0  # noqa: E731
    scan = scan_shapes(refit, 2.0, stuck, _allows(0.5), (np.ones(1), threads))
    assert scan.exponent == pytest.approx(3.0, rel=0.1)  # about the least, found from x = 1
    assert scan.best.cost < 2.0
    assert (SHAPE_GRID[5], 1.0) in asked  # 2.83 tried again from the fresh start


def test_a_shape_interval_is_never_narrower_than_the_model_allows() -> None:
    fits = {d: None for d in (1.4, 1.5, 1.6)}
    low, high = shape_interval(1.5, [(1.5, None)], fits)
    assert (low, high) == pytest.approx((1.5 / SHAPE_MODEL_FACTOR, 1.5 * SHAPE_MODEL_FACTOR))
    # none tried beyond the standing: the plausible range's end
    standing = [(3.5, None), (4.0, None)]
    assert shape_interval(3.5, standing, {3.2: None, 3.5: None, 4.0: None}) == (
        pytest.approx(3.5 / SHAPE_MODEL_FACTOR),
        PLAUSIBLE_SHAPES[1],
    )
    # nor tried below: every plausible δ that way
    assert shape_interval(3.5, standing, {3.5: None, 4.0: None}) == PLAUSIBLE_SHAPES


# A LuGre contact of δ 0.87 and a large vs (seed 2035's sixth truth): at 4 096 counts the
# staircase held δ at 2, and the ramps fitted there put vs 39 % low, the edges missed by
# 10 ms (a third of a millisecond at δ 0.87).
TRUTH = {
    "fs": 0.17148,
    "fc": 0.11247,
    "vs": 0.03912,
    "sigma0": 660.4454,
    "sigma1": 9.04888,
    "sigma2": 0.0076,
    SHAPE: 0.87375,
}
COUNTS = 4096


@pytest.fixture(scope="module")
def ramps(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    sets = [f"sim.friction.{k}={v}" for k, v in TRUTH.items()]
    config = load_config(None, [*sets, f"encoder.counts_per_rev={COUNTS}"])
    return ramp_and_twin(config, tmp_path_factory.mktemp("shape"))


@pytest.mark.heavy
def test_the_ramps_edges_choose_the_curve_s_shape_and_vs_follows(ramps: tuple[Path, Path]) -> None:
    plant = plant_parameters(load_config(None, []).plant)
    q = 2.0 * math.pi / COUNTS
    found = fit_breakaway(
        ramps[0], q, TRUTH["fc"], TRUTH["sigma2"], plant, companions=(ramps[1],), scan=True
    )
    assert found.converged and found.rms < 1e-3
    assert found.exponent == pytest.approx(TRUTH[SHAPE], rel=0.15)
    assert found.vs == pytest.approx(TRUTH["vs"], rel=0.15)
    assert found.fs == pytest.approx(TRUTH["fs"], rel=0.03)
    for name in ("fs", "vs", SHAPE):
        lo, hi = found.interval[name]
        assert lo <= TRUTH[name] <= hi, (name, lo, hi)
    assert found.interval[SHAPE][1] < 2.0  # the paper's δ, where the staircase held it, out


def _scanned_fit(truth: dict[str, float], folder: Path) -> tuple[BreakawayFit, float]:
    """The truth's positive ramp and its twin at COUNTS, fitted with δ scanned (Fc and σ2
    held at the truth's), and the truth's bristle damping ratio."""
    sets = [f"sim.friction.{k}={v}" for k, v in truth.items()]
    config = load_config(None, [*sets, f"encoder.counts_per_rev={COUNTS}"])
    slow, fast = ramp_and_twin(config, folder)
    plant = plant_parameters(config.plant)
    q = 2.0 * math.pi / COUNTS
    found = fit_breakaway(
        slow, q, truth["fc"], truth["sigma2"], plant, companions=(fast,), scan=True
    )
    return found, truth["sigma1"] / (2.0 * math.sqrt(truth["sigma0"] * plant.inertia))


# δ 1.34, bristles damped at 0.43 (seed 2035's 30th truth): the scan chose the grid's 1.41,
# where the best ratio is 0.24 with vs 10 % low, its interval just short of the truth's.
BETWEEN = {
    "fs": 0.41081,
    "fc": 0.22500,
    "vs": 0.030732,
    "sigma0": 902.512,
    "sigma1": 20.3043,
    "sigma2": 0.0056203,
    SHAPE: 1.34046,
}


@pytest.mark.heavy
def test_delta_and_the_damping_ratio_are_freed_together_between_the_grids_points(
    tmp_path: Path,
) -> None:
    found, ratio = _scanned_fit(BETWEEN, tmp_path)
    assert found.exponent == pytest.approx(BETWEEN[SHAPE], rel=0.05)
    assert found.vs == pytest.approx(BETWEEN["vs"], rel=0.05)
    assert found.damping_ratio == pytest.approx(ratio, rel=0.25)
    assert found.rms < 0.4e-3
    for name in ("fs", "vs", SHAPE):
        lo, hi = found.interval[name]
        assert lo <= BETWEEN[name] <= hi, (name, lo, hi)
    lo, hi = found.interval["damping_ratio"]
    assert lo <= ratio <= hi


# δ 3.46, bristles damped at 0.32 (seed 2056's 69th case): the damping profile at the held
# δ 2 chose a ratio of 0.98, where the scan rejected δ 2.83 and 4 and kept 2, vs 63 % high.
STEEPER = {
    "fs": 0.53330,
    "fc": 0.41866,
    "vs": 0.0060234,
    "sigma0": 1300.956,
    "sigma1": 18.28398,
    "sigma2": 0.025606,
    SHAPE: 3.45636,
}


@pytest.mark.heavy
def test_a_scan_that_kept_the_held_delta_at_another_ratio_is_freed_where_the_edges_reject_it(
    tmp_path: Path,
) -> None:
    found, ratio = _scanned_fit(STEEPER, tmp_path)
    assert found.exponent == pytest.approx(STEEPER[SHAPE], rel=0.15)
    assert found.vs == pytest.approx(STEEPER["vs"], rel=0.15)
    assert found.damping_ratio == pytest.approx(ratio, rel=0.25)
    for name in ("fs", "vs", SHAPE):
        lo, hi = found.interval[name]
        assert lo <= STEEPER[name] <= hi, (name, lo, hi)
    # the interval about the δ freed is no narrower than the scan's floor
    lo, hi = found.interval[SHAPE]
    assert lo <= found.exponent / SHAPE_MODEL_FACTOR
    assert hi >= min(found.exponent * SHAPE_MODEL_FACTOR, PLAUSIBLE_SHAPES[1])


def test_a_staircase_delta_past_the_plausible_range_does_not_hold_the_ramps_scan(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A staircase's free δ of 8 (its bound; seed 2035's second truth at 4 096 counts, of
    the paper's 2): the scanning ramp is held first at the paper's 2, and the other ramp at
    the δ its scan chose; a plausible staircase δ is held as it is."""
    held: list[tuple[float, bool]] = []

    def fitted(*args: Any, exponent: float, scan: bool, **kwargs: Any) -> BreakawayFit:
        del args, kwargs
        held.append((exponent, scan))
        interval = {SHAPE: (1.4, 2.8)} if scan else {}
        return BreakawayFit(0.2, 0.02, 3000.0, 50, interval, exponent=2.2 if scan else exponent)

    monkeypatch.setattr(identify_evidence, "fit_breakaway", fitted)
    names = ("breakaway+", "breakaway-")
    for staircase_shape, first in ((8.0, 2.0), (0.3, 2.0), (0.6, 0.6), (4.0, 4.0)):
        held.clear()
        curve = fit.StaticFit(0.12, 0.2, 0.01, 0.015, {}, 0.0, 0.0, 8, exponent=staircase_shape)
        identify_evidence.breakaway_fits(
            load_config(None, []),
            "lugre",
            {name: tmp_path / name for name in names},
            dict.fromkeys(names, 0.3),
            dict.fromkeys(names, curve),
            scan=True,
        )
        assert held == [(first, True), (2.2, False)], staircase_shape


def _sliding_levels(exponent: float) -> list[fit.Level]:
    truth = np.array([0.3, 0.42, 0.015, 0.025])
    return [
        fit.Level(
            s * v, s * v, float(fit.static_curve(truth, np.array([s * v]), exponent)[0]), 100, 5.0
        )
        for v in np.geomspace(0.05, 1.0, 6)  # only fast levels: δ barely shows
        for s in (1.0, -1.0)
    ]


def _scanned_ramp(exponent: float, interval: tuple[float, float]) -> BreakawayFit:
    return BreakawayFit(0.42, 0.015, 1000.0, 100, {SHAPE: interval}, exponent=exponent)


def test_the_static_curve_takes_the_ramps_delta_where_theirs_is_the_narrower() -> None:
    levels = _sliding_levels(1.0)
    obs = Observations(levels, {}, {}, {}, [], 0.0)
    loose = fit.fit_static(levels, 0.0)  # too few slow levels: δ held at 2, none fitted
    assert SHAPE not in loose.interval
    ramps = {"breakaway+": _scanned_ramp(1.0, (0.8, 1.25)), "breakaway-": BreakawayFit(0, 0, 0, 0)}
    shaped = _shaped_by_ramps(obs, loose, ramps, 0.0)
    assert shaped.exponent == 1.0 and shaped.interval[SHAPE] == (0.8, 1.25)
    assert shaped.shape.startswith("from the breakaway edges")
    # at the levels' own δ, held: the same curve a fit at δ 1 gives
    assert shaped.fs == pytest.approx(fit.fit_static(levels, 0.0, exponent=1.0).fs)
    # a staircase's δ known better than the ramps' and agreeing with them stays
    sure = dataclasses.replace(
        loose, exponent=1.1, interval={**loose.interval, SHAPE: (0.95, 1.15)}
    )
    assert _shaped_by_ramps(obs, sure, ramps, 0.0) is sure
    # ... one that excludes theirs (and they it) is a contradiction: the ramps' δ, written
    # with an interval spanning both, and said so
    wrong = dataclasses.replace(loose, exponent=5.3, interval={**loose.interval, SHAPE: (4.5, 6.1)})
    contradicted = _shaped_by_ramps(obs, wrong, ramps, 0.0)
    assert contradicted.exponent == 1.0 and contradicted.interval[SHAPE] == (0.8, 6.1)
    assert "contradict" in contradicted.shape
    # no ramp scanned: nothing moves
    assert _shaped_by_ramps(obs, loose, {"breakaway-": ramps["breakaway-"]}, 0.0) is loose
    # the staircase's path rejected: its δ goes with it, however sure, and the ramps' is
    # written with their own interval; where the ramps chose that δ already, nothing moves
    wide = {"breakaway+": _scanned_ramp(1.0, (0.5, 2.0)), "breakaway-": BreakawayFit(0, 0, 0, 0)}
    assert _shaped_by_ramps(obs, sure, wide, 0.0) is sure
    overruled = _shaped_by_ramps(obs, sure, wide, 0.0, levels_rejected=True)
    assert overruled.exponent == 1.0 and overruled.interval[SHAPE] == (0.5, 2.0)
    assert "rejected with its path" in overruled.shape
    assert _shaped_by_ramps(obs, shaped, wide, 0.0, levels_rejected=True) is shaped


# δ 0.55 (an exponent the validation draws): the Stribeck curve's long tail reaches the
# staircase's resolved levels, which a δ-2 curve with a wide vs fits, so the staircase is
# the path preferred and the ramps were fitted at its δ. Its Fs and vs predict the ramps
# badly, so the ramps' path is written; fitted at the staircase's δ 2 it had vs 59 % low and
# Fs 3.6 % low outside its interval.
LONG_TAIL = {
    "fs": 0.5,
    "fc": 0.33,
    "vs": 0.02,
    "sigma0": 3000.0,
    "sigma1": 40.0,
    "sigma2": 0.01,
    SHAPE: 0.55,
}


@pytest.mark.heavy
def test_the_ramps_path_written_over_a_preferred_staircase_has_its_delta_scanned(
    tmp_path: Path,
) -> None:
    sets = [f"sim.friction.{k}={v}" for k, v in LONG_TAIL.items()]
    sets += [f"encoder.counts_per_rev={COUNTS}", "encoder.velocity_source=model"]
    found = identify(load_config(None, sets), "lugre", tmp_path, say=lambda line: None)
    assert found.decision is not None and found.decision.path == "breakaway"
    assert "the staircase pins Fs and vs down" in found.notes["fs"]  # the path preferred
    assert found.notes[SHAPE].startswith("from the breakaway edges")
    lo, hi = found.static.interval[SHAPE]
    assert lo <= LONG_TAIL[SHAPE] <= hi < 2.0
    assert found.static.vs == pytest.approx(LONG_TAIL["vs"], rel=0.25)
    assert found.static.fs == pytest.approx(LONG_TAIL["fs"], rel=0.015)
    lo, hi = found.static.interval["vs"]
    assert lo <= LONG_TAIL["vs"] <= hi
