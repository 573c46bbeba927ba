"""A GMS contact's attraction (and vs) from a sliding sine: the identify PI holds a velocity
v0 + a·sin(2πft) inside the Stribeck region, never reversing, and the command it needed,
folded over the sine's periods, is compared with the same experiment on the rig as
identified, simulated at each candidate attraction and vs.

Why: while the contact slides, each element's force follows α_i·g(v) with a lag of
α_i·g/(k·C) (the attraction C sets how fast it catches up), and a sine down and up the
Stribeck curve turns that lag into the shape of the command's loop. The breakaway ramps see
the attraction only traded against vs (identify_gms_ramp): on seed 2060's fifteen GMS truths
at 65 536 counts the ramps put it within ±50 % on 60 % of them, and the two whose observers
tracked past 2× the exact one's mse were the two whose attraction was off by a factor
(−67 %, ×6.6; with the truth's attraction swapped in they tracked 1.00× and 1.22×).

The comparison is by simulation of the whole experiment (the loop, the estimator, the
encoder, the PI), not by a model of the loop: the folded command of the rig and of its
simulation share every effect but the contact's, so no velocity is differentiated and the
estimator's lag cancels. This module holds the fit; the caller supplies the simulation.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.optimize import minimize, minimize_scalar

from rtctl.offline.identify_fit import fits_as_well, read_columns
from rtctl.offline.identify_gms_ramp import VS_GRID

# The attraction searched (rad/s): the breakaway fits' range, past the plausible 0.01-0.05
# both ways (identify_breakaway.GMS_LOG_ATTRACTION)
ATTRACTION_RANGE = (0.005, 0.1)
ATTRACTION_POINTS = 9  # a factor 1.45 apart
# vs searched: its written interval, inside the GMS ramps' grid (past the plausible
# 0.004-0.04 both ways) ...
VS_RANGE = (VS_GRID[0], VS_GRID[-1])
VS_STEP = 1.45  # ... at most this factor apart, ...
VS_POINTS = (3, 9)  # ... in at least and at most this many points
# The refinement: a grid this many points a side about the best, at half the coarse steps,
# then a simplex from there: a grid point alone left vs up to 10 % off where the staircase
# had it within 1 % (seed 2060's GMS truths at 65 536 counts)
REFINE_POINTS = 3
POLISH_EVALUATIONS = 16
POLISH_TOLERANCE = 0.005  # log10: about 1 %
BINS = 40  # the folded command's phase bins
# What the folded command cannot tell apart beyond noise: the simulated rig is the rig as
# identified, its static curve a fit's; no interval is narrower than this factor either way.
MODEL_FACTOR = 1.25


@dataclass(frozen=True)
class SlideFit:
    """The attraction and vs the sliding sine's command chose, their 95 % intervals (the
    candidates that fit as well as the best within an F-test, widened by a grid step and
    MODEL_FACTOR), the best rms misfit, and whether either best sat on its grid's edge (the
    truth may lie beyond what was searched)."""

    attraction: float
    vs: float
    interval: dict[str, tuple[float, float]]
    rms: float
    on_edge: tuple[str, ...]
    simulations: int


Simulate = Callable[[float, float], np.ndarray]  # (vs, attraction) -> folded command


def folded_command(path: Path, frequency_hz: float, lead_s: float, bins: int = BINS) -> np.ndarray:
    """The recording's mean command in each of `bins` phase bins of the sine, past its first
    `lead_s` (the loop settling onto the sine); nan in a bin no sample fell in."""
    c, _ = read_columns(path)
    return fold(c["t"], c["u"], frequency_hz, lead_s, bins)


def fold(
    t: np.ndarray, u: np.ndarray, frequency_hz: float, lead_s: float, bins: int = BINS
) -> np.ndarray:
    """The mean of `u` in each of `bins` phase bins of the sine, over the times `t` past
    `lead_s`; nan in a bin no sample fell in."""
    keep = t >= lead_s
    phase = np.minimum((np.mod(t[keep] * frequency_hz, 1.0) * bins).astype(np.int64), bins - 1)
    sums = np.bincount(phase, weights=u[keep], minlength=bins)
    counts = np.bincount(phase, minlength=bins)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(counts > 0, sums / np.maximum(counts, 1), np.nan)


def misfit(simulated: np.ndarray, measured: np.ndarray) -> float:
    """The rms difference of two folded commands over the bins both have."""
    both = np.isfinite(simulated) & np.isfinite(measured)
    if not both.any():
        return math.inf
    return float(np.sqrt(np.mean((simulated[both] - measured[both]) ** 2)))


def inside(value: float, bounds: tuple[float, float]) -> bool:
    """Whether `value` lies within `bounds`, allowing for rounding at the ends."""
    return bounds[0] * (1.0 - 1e-9) <= value <= bounds[1] * (1.0 + 1e-9)


def vs_grid(interval: tuple[float, float]) -> np.ndarray:
    """vs candidates across `interval` clipped to VS_RANGE, log-spaced at most VS_STEP apart."""
    lo = min(max(interval[0], VS_RANGE[0]), VS_RANGE[1])
    hi = max(min(interval[1], VS_RANGE[1]), lo)
    steps = math.ceil(math.log(hi / lo) / math.log(VS_STEP)) + 1 if hi > lo else 1
    return np.geomspace(lo, hi, min(max(steps, VS_POINTS[0]), VS_POINTS[1]))


def fit_slide(
    measured: np.ndarray,
    simulate: Simulate,
    vs_interval: tuple[float, float],
    start: float = math.sqrt(ATTRACTION_RANGE[0] * ATTRACTION_RANGE[1]),
) -> SlideFit:
    """The (vs, attraction) whose simulated folded command is nearest the rig's: log grids
    searched a line at a time (vs across `vs_interval`, from the attraction `start`), refined
    about the best at half their steps and polished by a simplex; each value's interval the
    extent of the candidates that fit as well (fits_as_well, on the bins less the two
    values), widened as SlideFit says."""
    attractions = np.geomspace(*ATTRACTION_RANGE, ATTRACTION_POINTS)
    speeds = vs_grid(vs_interval)
    tried: dict[tuple[float, float], float] = {}

    def at(vs: float, attraction: float) -> float:
        key = (vs, attraction)
        if key not in tried:
            tried[key] = misfit(simulate(vs, attraction), measured)
        return tried[key]

    # along vs at the attraction given, along the attraction at the best vs, along vs again
    # at the best attraction: the valley runs nearly along the axes (the attraction sets the
    # loop's lag, vs its depth), and the whole grid cost twice the simulations for the same
    # values (seeds 2059 and 2060's GMS truths at 65 536 counts)
    given = float(attractions[np.argmin(np.abs(np.log(attractions / start)))])
    best_vs = min((float(vs) for vs in speeds), key=lambda vs: at(vs, given))
    best_c = min((float(c) for c in attractions), key=lambda c: at(best_vs, c))
    best_vs = min((float(vs) for vs in speeds), key=lambda vs: at(vs, best_c))
    c_step = math.sqrt(attractions[1] / attractions[0])
    v_step = math.sqrt(speeds[1] / speeds[0]) if speeds.size > 1 else 1.0
    offsets = range(-(REFINE_POINTS // 2), REFINE_POINTS // 2 + 1)
    for i in offsets if v_step > 1.0 else (0,):
        for j in offsets:
            vs, c = best_vs * v_step**i, best_c * c_step**j
            if inside(c, ATTRACTION_RANGE) and inside(vs, (speeds[0], speeds[-1])):
                at(float(vs), float(c))
    _polish(tried, at, (float(speeds[0]), float(speeds[-1])), v_step, c_step)
    (best_vs, best_c), rms = min(tried.items(), key=lambda kv: kv[1])
    dof = int(np.isfinite(measured).sum()) - 2
    kept = [key for key, r in tried.items() if fits_as_well(r, rms, dof)]
    steps = {"vs": v_step, "attraction": c_step}
    interval = {}
    on_edge = []
    for index, name in enumerate(("vs", "attraction")):
        values = [key[index] for key in kept]
        lo = min(values) / (steps[name] * MODEL_FACTOR)
        hi = max(values) * steps[name] * MODEL_FACTOR
        interval[name] = (lo, hi)
    if best_c <= attractions[0] or best_c >= attractions[-1]:
        on_edge.append("attraction")
    if speeds.size > 1 and (best_vs <= speeds[0] or best_vs >= speeds[-1]):
        on_edge.append("vs")
    return SlideFit(best_c, best_vs, interval, rms, tuple(on_edge), len(tried))


def _polish(
    tried: dict[tuple[float, float], float],
    at: Callable[[float, float], float],
    vs_bounds: tuple[float, float],
    v_step: float,
    c_step: float,
) -> None:
    """A Nelder-Mead simplex in (log10 vs, log10 attraction) from the best tried, half a
    refinement step wide, inside the ranges searched; what it tries joins `tried` (vs held
    where its range is one value)."""
    best_vs, best_c = min(tried, key=tried.__getitem__)
    c_bounds = (math.log10(ATTRACTION_RANGE[0]), math.log10(ATTRACTION_RANGE[1]))
    if v_step > 1.0:
        lo, hi = math.log10(vs_bounds[0]), math.log10(vs_bounds[1])
        start = np.array([math.log10(best_vs), math.log10(best_c)])
        dv, dc = math.log10(v_step) / 2.0, math.log10(c_step) / 2.0
        simplex = start + np.array([[0.0, 0.0], [dv, 0.0], [0.0, dc]])
        minimize(
            lambda x: at(10.0 ** float(x[0]), 10.0 ** float(x[1])),
            start,
            method="Nelder-Mead",
            bounds=[(lo, hi), c_bounds],
            options={
                "initial_simplex": simplex,
                "maxfev": POLISH_EVALUATIONS,
                "xatol": POLISH_TOLERANCE,
                "fatol": 0.0,
            },
        )
    else:
        minimize_scalar(
            lambda x: at(best_vs, 10.0 ** float(x)),
            bounds=c_bounds,
            method="bounded",
            options={"maxiter": POLISH_EVALUATIONS, "xatol": POLISH_TOLERANCE},
        )
