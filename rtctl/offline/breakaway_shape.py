"""The Stribeck curve's δ from a breakaway ramp's edges: where a coarse encoder's staircase
cannot show it (its slow levels stick, so δ is held at the paper's 2 with every plausible δ
allowed), the edges after breakaway can. The load accelerates through vs there, and how fast
it does is the curve's shape: at 4 096 counts the edges of drawn LuGre truths of δ 0.87-1.09
were missed 6-8× worse at δ 2 than at δ 1, and the vs fitted at δ 2 was 22-41 % low.

The scan refits the ramp (its twin with it) at each δ of SHAPE_GRID, each started from its
neighbour's fit (outward from the δ held), since a fit started from afar lands on a wall of
the valley it should follow; then once more where a parabola through the best and its
sampled neighbours (in log δ) puts the least miss. Which δ the edges do not reject is a
profile likelihood's bound at 95 %, as for the bristles' damping ratio.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from rtctl.offline.identify_fit import PLAUSIBLE_SHAPES

# Log-spaced over the plausible range: √2 apart, so a δ between two sampled ones is found by
# the parabola, and the interval's ends (the next δ sampled past the last one standing) are
# never nearer than a factor √2.
SHAPE_GRID = tuple(float(d) for d in np.geomspace(*PLAUSIBLE_SHAPES, 7))
# Each refit starts from its neighbour's and moves little; one that has not settled in this
# many is on a wall, and its miss so far is a bound on what that δ allows.
SCAN_EVALUATIONS = 40
RESTART_EVALUATIONS = 200  # a restart from the usual start: a whole fit's budget
# A δ whose edges are missed this many times worse than the best so far, and worse than the
# δ before it, is past the valley's wall: the δ beyond it are not tried.
WALL = 10.0
# What the edges cannot show of δ: the simulated contact is a model of the rig's, integrated
# another way; scans whose refits stood only at one δ put it 18-23 % off on two of 14 drawn
# truths at 4 096 counts. No interval is narrower than a factor of this either way.
SHAPE_MODEL_FACTOR = 1.25


PAPERS_SHAPE = 2.0


def scan_start(exponent: float) -> float:
    """The δ a scanning fit is held at first: the staircase's where it is plausible
    (PLAUSIBLE_SHAPES), else the paper's 2. A staircase's free δ past that range is its fit
    failing (its slow levels stuck), not the contact: one of 8, at its bound, on a truth of
    2 held the first fit in a valley of the wrong vs (37 % low, its edges missed by 3.7 ms
    rms where the truth's miss by 0.4), and the scan, walking back from 8, stopped at 2.25
    with vs 10 % low and the bristles' damping ratio at its bound (4 096 counts, seed 2035);
    one of 5.3 on a truth of 1.1 stopped at 2.8 with vs 49 % low (seed 2042)."""
    lo, hi = PLAUSIBLE_SHAPES
    return exponent if lo <= exponent <= hi else PAPERS_SHAPE


@dataclass(frozen=True)
class ShapeScan:
    exponent: float  # the held δ where the edges allow it, else the one missed least
    best: Any  # its least_squares result
    standing: list[tuple[float, Any]]  # (δ, refit) of those the edges do not reject
    interval: tuple[float, float]  # the δ the edges allow, 95 %
    spent: int  # simulations


def scan_shapes(
    refit: Callable[[float, np.ndarray, int], Any],
    held: float,
    start: Any,
    allows: Callable[[Any], Callable[[Any], bool]],
    restart: tuple[np.ndarray, Callable[[Any], bool]] | None = None,
) -> ShapeScan:
    """δ along SHAPE_GRID and `held`: `refit(δ, x, budget)` is the ramp's fit at δ from
    parameters x in at most `budget` simulations (a least_squares result), `start` the fit
    at `held`; `allows(best)` says which refits the edges do not reject beside the best.
    With `restart` (x, threads), for a held fit that did not thread the edges: a refit that
    does not thread them either is tried again from x (a fit stuck in another valley at
    δ 2 followed it along the scan, where one from the usual start threaded at δ 4). The
    δ held is kept where the edges do not reject it: the staircase's, or the paper's."""
    fits: dict[float, Any] = {held: start}
    spent = 0

    def tried(shape: float, x: np.ndarray) -> Any:
        nonlocal spent
        fit = refit(shape, x, SCAN_EVALUATIONS)
        spent += int(fit.nfev)
        if restart is not None and not restart[1](fit):
            again = refit(shape, restart[0], RESTART_EVALUATIONS)
            spent += int(again.nfev)
            fit = again if again.cost < fit.cost else fit
        fits[shape] = fit
        return fit

    for side in (
        [d for d in SHAPE_GRID if d > held],
        [d for d in reversed(SHAPE_GRID) if d < held],
    ):
        before = start
        for shape in side:
            fit = tried(shape, before.x)
            least = min(float(f.cost) for f in fits.values())
            if fit.cost > WALL * least and fit.cost > before.cost:
                break
            before = fit
    best = min(fits.values(), key=lambda f: float(f.cost))
    if not allows(best)(start):
        vertex = _vertex(fits)
        if vertex is not None:
            nearest = min(fits, key=lambda d: abs(math.log(d / vertex)))
            tried(vertex, fits[nearest].x)
    exponent, best = min(fits.items(), key=lambda item: float(item[1].cost))
    allowed = allows(best)
    standing = sorted(((d, f) for d, f in fits.items() if allowed(f)), key=lambda item: item[0])
    if allowed(start):
        exponent = held
    interval = shape_interval(exponent, standing, fits)
    return ShapeScan(exponent, fits[exponent], standing, interval, spent)


def shape_interval(
    exponent: float, standing: list[tuple[float, Any]], fits: dict[float, Any]
) -> tuple[float, float]:
    """The δ the edges allow around the best, `exponent`: the profile is sampled, so a
    bound lies between a δ standing and the next one tried beyond it, taken as that one
    (where none was tried beyond, the plausible range's end); never narrower than
    SHAPE_MODEL_FACTOR either way; clipped to PLAUSIBLE_SHAPES."""
    tried = sorted(fits)
    lowest, highest = standing[0][0], standing[-1][0]
    below = [d for d in tried if d < lowest]
    above = [d for d in tried if d > highest]
    floor_low, floor_high = shape_floor(exponent)
    low = min(max(below) if below else PLAUSIBLE_SHAPES[0], floor_low)
    high = max(min(above) if above else PLAUSIBLE_SHAPES[1], floor_high)
    return (max(low, PLAUSIBLE_SHAPES[0]), min(high, PLAUSIBLE_SHAPES[1]))


def shape_floor(exponent: float) -> tuple[float, float]:
    """The narrowest interval δ has about `exponent`: SHAPE_MODEL_FACTOR either way, clipped
    to PLAUSIBLE_SHAPES."""
    low, high = exponent / SHAPE_MODEL_FACTOR, exponent * SHAPE_MODEL_FACTOR
    return (max(low, PLAUSIBLE_SHAPES[0]), min(high, PLAUSIBLE_SHAPES[1]))


def _vertex(fits: dict[float, Any]) -> float | None:
    """Where a parabola through the best sampled δ and its two neighbours (cost against
    log δ) has its least, strictly between the neighbours; None at the grid's end, or where
    the three do not curve upward."""
    tried = sorted(fits)
    costs = [float(fits[d].cost) for d in tried]
    i = int(np.argmin(costs))
    if i == 0 or i == len(tried) - 1:
        return None
    x = np.log(np.array(tried[i - 1 : i + 2]))
    y = np.array(costs[i - 1 : i + 2])
    a, b, _ = np.polyfit(x, y, 2)
    if a <= 0.0:
        return None
    at = float(-b / (2.0 * a))
    if not x[0] < at < x[2] or abs(at - x[1]) < 1e-3:
        return None
    return math.exp(at)
