"""Fs, vs and the elements' attraction from a GMS breakaway ramp, by simulation from the
recording's start, with the elements' stiffness bounded by what the presliding sine found.

A GMS ramp's edges land on a sharp, cliffed valley in (Fs, vs): at the truth a slice in Fs
is a V about ±0.25 % wide, a cliff on its high side; a least-squares fit from one start
stops short of it (from the breakaway fit's usual starts, vs was worse on 6 of 11 truths).
So vs is searched on a grid, Fs and where the load started fitted at each, and the best
two points are refined with everything free. The contact is simulated from the recording's
start (BreakawaySimulator's from_start): its nearly undamped elements ring from there on,
and only so does the true contact cross the rig's edges.

What the edges trade vs against is the elements' stiffness (tools/study_gms_ramps.py): with
the truth's held, the grid put vs within 15 % on 13 of 15 drawn truths and the attraction
within 9 % (median); with it free, on 4. The presliding sine gives it where it moved three
counts or more (within 2 % on most soft contacts), and a lower bound where it did not; the
fit keeps the stiffness inside what the sine allows, and where the sine only bounds it,
the grid is repeated at a few stiffnesses above that bound. The ramp's faster twin, where
it ran, is fitted with it from the ramp's own refits (docs/identification.md: with it, the
identified observer within 2x of the exact one on 15 of 15 development truths at 4 096
counts, against 12). The Stribeck exponent is held at the static curve's, and freed with
the rest where the edges reject it: a coarse encoder's staircase leaves it at the paper's 2,
and the edges after breakaway show the curve's shape.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import least_squares

from rtctl.config.models import GmsParams
from rtctl.core.plant_model import PlantParameters
from rtctl.offline.breakaway_shape import ShapeScan, scan_shapes, shape_floor
from rtctl.offline.identify_breakaway import (
    GMS_LOG_ATTRACTION,
    MODEL_LOG_STIFFNESS,
    SHAPE_SCALE,
    BreakawayFit,
    BreakawaySimulator,
    BreakawayTrace,
    _edge_spread,
    _edges_allow,
    _exp10,
    _threads,
    coarseness,
)
from rtctl.offline.identify_decide import hull
from rtctl.offline.identify_fit import PLAUSIBLE_SHAPES, SHAPE, Z95

VS_GRID = tuple(float(v) for v in np.geomspace(0.003, 0.06, 14))  # past 0.004-0.04 both ways
GRID_EVALUATIONS, REFINE_EVALUATIONS = 40, 200  # per grid point (Fs, start); per refit
# least_squares' ftol and xtol: the edges are known to a cycle, and a grid point's fit
# need only rank it (seed 2035's truths: the same vs as at 1e-8, in half the evaluations)
GRID_TOLERANCE, REFINE_TOLERANCE = 1e-4, 1e-5
# Where the sine only bounds the stiffness from below (a stiff contact moves a count or two
# at 4 096 counts), the grid runs at these multiples of that bound: the bound sat at 0.57-0.76
# of the truth on seed 2050's stiff contacts, and a fit from the bound alone stayed near it
# with vs up to 74 % low.
ABOVE_BOUND = (1.0, 1.5, 2.25)
# The sine's stiffness is the fit's start, not a wall: its interval from one sine excluded
# a soft contact's truth (−10.6 %, 14 counts peak to peak), which the ramp's edges put within
# 1 %; the fit may move this factor past the sine's interval either way.
SINE_SLACK = 1.25
# What one ramp cannot show, with the stiffness the sine gives: with the truth's stiffness
# held, fits that threaded the edges landed up to 33 % off in vs (3.8 % median) and 0.8 % in
# Fs (seed 2050's 15 truths at 4 096 counts, tools/study_gms_ramps.py); no interval is
# narrower than these shares of its value.
GMS_MODEL_SHARE = {"fs": 0.01, "vs": 0.20}
# What one ramp cannot show of the attraction: with the truth's stiffness held, fits that
# threaded the edges put it 9 % off (median), up to 33 % (seed 2050); no interval is narrower
# than this factor either way (log10).
MODEL_LOG_ATTRACTION = 0.15
# Those floors were measured at 4 096 counts; a coarser encoder's ramp shows less, in
# proportion to its count: at 1 024 counts, with the ramps sliding to the 0.2 rad/s stop,
# threaded fits put vs 0.46-1.50 times the truth and the attraction 0.31-3.8 times
# (development seed 2035's 15 GMS truths), where the 4 096-count floors left 4 and 5 of the
# 15 intervals short of the truth. Scaled by the count's size (coarseness), the intervals
# covered 86 of those truths' 90 (truth, parameter) pairs, against 77. (FLOORS_COUNTS,
# coarseness: rtctl.offline.identify_breakaway, whose LuGre floors scale so too.)
# The ramp's own climb below Fc gives each element's stiffness where it crosses two count
# edges (climb_stiffness): within 1.1 % on the 8 of seed 2050's 15 ramps at 4 096 counts it
# did, where the sine from the same contacts read down to 10.6 % low, its interval excluding
# the truth's. The fit searches this factor about it.
CLIMB_SLACK = 1.1
STIFFEST = 2.5  # log10 of the stiffest element searched (each element's k; truths 10-100)
# The other direction's ramp of a contact already fitted is searched this many of VS_GRID's
# steps either side of that fit's vs (at one step, vs was 30 % off where the whole grid had
# it within 5 %, on one of seed 2035's 15 truths)
NEAR_STEPS = 2
# A fit whose edges miss by more than this many cycles (rms) has not found the valley: it
# is reported not converged, its intervals the whole range searched.
THREADED_CYCLES = 2.0


@dataclasses.dataclass(frozen=True)
class StiffnessEvidence:
    """What the presliding sine says of each element's stiffness: its value where it moved
    enough counts to determine it (`determined`), and its 95 % interval (the lower end the
    softest the data allow, the upper infinite where it stayed inside a count)."""

    value: float
    interval: tuple[float, float]
    determined: bool
    climb: float | None = None  # the ramp's climb's (climb_stiffness), where it gives one

    def bounds(self) -> tuple[float, float]:
        """log10 of the stiffness the fit searches: the sine's interval with SINE_SLACK and
        the climb's with CLIMB_SLACK, no stiffer than STIFFEST."""
        lo, hi = self.interval
        if self.climb is not None:
            lo, hi = min(lo, self.climb / CLIMB_SLACK), max(hi, self.climb * CLIMB_SLACK)
        upper = min(math.log10(hi * SINE_SLACK), STIFFEST) if math.isfinite(hi) else STIFFEST
        lower = min(math.log10(lo / SINE_SLACK), upper - 0.1)
        return lower, upper

    def starts(self) -> tuple[float, ...]:
        """log10 of the stiffnesses the grid runs at: the climb's where it gives one, and
        the sine's where it determined it, else ABOVE_BOUND times the sine's lower bound."""
        lower, upper = self.bounds()
        sine: tuple[float, ...]
        if self.determined:
            sine = (min(max(math.log10(self.value), lower), upper),)
        else:
            sine = tuple(min(math.log10(self.interval[0] * m), upper) for m in ABOVE_BOUND)
        if self.climb is None:
            return sine
        climb = math.log10(self.climb)
        # a sine's start within the climb's slack of it adds nothing
        return (climb, *(k for k in sine if abs(k - climb) > math.log10(CLIMB_SLACK)))


# A ramp's fitted stretch ends where the load has moved this far: twelve counts at 4 096
# counts, the resolution the fit was developed at. A finer encoder's twelve counts end inside
# the presliding: the elements, stuck, carry the load Fs/(N·k) before any slips (3.8 mrad, 40
# counts at 65 536, on seed 2065's case 99), so its fits threaded the edges with Fs 17-21 %
# low and vs anywhere. Counted in rad, no coarser encoder's stretch is shorter than 12 counts.
STRETCH_RAD = 12 * 2.0 * math.pi / 4096


def stretch_counts(rad_per_count: float) -> int:
    """The counts a GMS ramp's fitted stretch runs to (STRETCH_RAD), twelve at the least."""
    return max(12, round(STRETCH_RAD / rad_per_count))


# the fitted vector: Fs, vs, log10 stiffness, where the load started, log10 attraction
NAMES = ("fs", "vs", "stiffness", "start", "attraction")


def fit_gms_ramp(
    path: Path,
    rad_per_count: float,
    fc: float,
    sigma2: float,
    plant: PlantParameters,
    gms: GmsParams,
    stiffness: StiffnessEvidence,
    exponent: float = 2.0,
    start_share: float = 0.9,
    travel_counts: int | None = None,
    substeps: int = 2,
    near: BreakawayFit | None = None,
    companions: tuple[Path, ...] = (),
) -> BreakawayFit:
    """One GMS ramp's Fs, vs, elements' stiffness and attraction (Fc, σ2 and δ held from the
    static curve; the elements' damping and count as `gms` has them, their fractions equal),
    fitted to its count edges' times from `start_share`·Fc until the load moved
    `travel_counts` (by default stretch_counts'): vs on VS_GRID at each of `stiffness`'s
    starts, then the best two
    refined with every parameter free. The intervals: the refit's Jacobian with the edges'
    scatter floored at a cycle's quantisation, spanning the other refit where the edges do
    not reject it, and no narrower than what one ramp cannot show (GMS_MODEL_SHARE, and
    MODEL_LOG_ATTRACTION); a fit that does not thread the edges has every range searched.
    `near`, the same contact's other ramp's fit (the other direction's): the grid is first
    run about its vs (NEAR_STEPS), at its stiffness and attraction, and the whole grid only
    where that does not thread the edges (identifications took half the time).
    `companions`, the same direction's faster twins (identify.fast_ramp_rate): fitted with
    it, one contact and each its own start; how the breakaway moves with the ramp's rate is
    what sets the attraction apart from vs, which one ramp trades against each other."""
    if travel_counts is None:
        travel_counts = stretch_counts(rad_per_count)
    if stiffness.climb is None:
        climbed = climb_stiffness(path, rad_per_count, fc, gms.elements, travel_counts)
        stiffness = dataclasses.replace(stiffness, climb=climbed)
    # a twin that moved too few counts is left out, not the ramp
    sims = BreakawaySimulator.of_ramps(
        (path, *companions),
        rad_per_count,
        fc,
        sigma2,
        plant,
        dataclasses.replace(gms, fractions=None),
        start_share,
        travel_counts,
        substeps,
        exponent,
        from_start=True,
    )
    sim = sims[0]
    elements = sim.gms
    assert elements is not None
    log_lo, log_hi = stiffness.bounds()
    # NAMES' vector, then each companion's start
    twins = len(sims) - 1
    lower = np.array([fc, 1e-4, log_lo, -0.5, GMS_LOG_ATTRACTION[0], *[-0.5] * twins])
    upper = np.array([max(10.0 * fc, 1.0), 1.0, log_hi, 0.5, GMS_LOG_ATTRACTION[1]])
    upper = np.append(upper, [0.5] * twins)
    scale = np.array([0.05, 0.005, 0.3, 0.2, 0.3, *[0.2] * twins])
    starts_at = [3, *range(len(NAMES), len(NAMES) + twins)]  # each ramp's start's index
    evaluations = 0

    shape_at, held_shape = len(NAMES) + twins, exponent  # δ's index, where it is fitted too
    # δ's bounds last: a fit at the δ held has a vector one shorter and never frees it
    lower = np.append(lower, PLAUSIBLE_SHAPES[0])
    upper = np.append(upper, PLAUSIBLE_SHAPES[1])
    scale = np.append(scale, SHAPE_SCALE)

    def residual(x: np.ndarray, joint: bool) -> np.ndarray:
        """The edges missed: the first ramp's, and with `joint` its twins' too; at δ
        x[shape_at] where the vector has it, else the δ held."""
        contact = dataclasses.replace(elements, attraction=10.0 ** float(x[4]))
        shape = float(x[shape_at]) if x.size > shape_at else held_shape
        misses = []
        for ramp, start in zip(sims if joint else sims[:1], starts_at, strict=False):
            ramp.gms, ramp.exponent = contact, shape
            misses.append(ramp.residual(np.array([x[0], x[1], x[2], x[start]])))
        miss: np.ndarray = np.concatenate(misses)
        return miss

    def fit(
        x0: np.ndarray, free: list[int], budget: int, tolerance: float, joint: bool = False
    ) -> Any:
        nonlocal evaluations

        def part(y: np.ndarray) -> np.ndarray:
            x = x0.copy()
            x[free] = y
            return residual(x, joint)

        fitted = least_squares(
            part,
            np.clip(x0[free], lower[free], upper[free]),
            bounds=(lower[free], upper[free]),
            x_scale=scale[free],
            max_nfev=budget,
            ftol=tolerance,
            xtol=tolerance,
        )
        evaluations += int(fitted.nfev)
        x = x0.copy()
        x[free] = fitted.x
        fitted.whole = x
        return fitted

    trace = sim.trace
    fs_start = max(float(trace.u[int(trace.edge_times[0])]), 1.02 * fc)

    def placed(x: np.ndarray) -> np.ndarray:
        """`x` with the first ramp's start where its candidate crosses its first edge on
        time (BreakawaySimulator.placed_start)."""
        sim.gms = dataclasses.replace(elements, attraction=10.0 ** float(x[4]))
        sim.exponent = held_shape
        x[3] = sim.placed_start(np.array([x[0], x[1], x[2], 0.0]))
        return x

    def search(
        starts: list[tuple[float, float, float]], refined: int, stiffness_free: bool = False
    ) -> list[Any]:
        """Fs and the start fitted at each (vs, log10 k, log10 attraction) of `starts` (and
        with `stiffness_free` the stiffness, from a start placed on the first edge), the
        best `refined` of them refitted with everything free: the refits, best first."""
        free = [0, 2, 3] if stiffness_free else [0, 3]
        grid = []
        for vs, log_k, log_a in starts:
            x0 = np.array([fs_start, vs, log_k, 0.0, log_a, *[0.0] * twins])
            x0 = placed(x0) if stiffness_free else x0
            grid.append(fit(x0, free, GRID_EVALUATIONS, GRID_TOLERANCE))
        grid.sort(key=lambda fitted: float(fitted.cost))
        refits = [
            fit(start.whole, list(range(len(NAMES))), REFINE_EVALUATIONS, REFINE_TOLERANCE)
            for start in grid[:refined]
        ]
        return sorted(refits, key=lambda fitted: float(fitted.cost))

    def threads(fitted: Any) -> bool:
        """Whether a fit threads the edges (THREADED_CYCLES)."""
        return _threads(fitted, trace.period, THREADED_CYCLES)

    refits: list[Any] = []
    if near is not None and near.converged and math.isfinite(near.attraction):
        # the same contact's other ramp: its vs and NEAR_STEPS grid steps either way, at its
        # stiffness and attraction
        step = VS_GRID[1] / VS_GRID[0]
        log_k = min(max(math.log10(near.stiffness), log_lo), log_hi)
        log_a = math.log10(near.attraction)
        steps = range(-NEAR_STEPS, NEAR_STEPS + 1)
        refits = search([(near.vs * step**n, log_k, log_a) for n in steps], 2)
    log_a = math.log10(elements.attraction)
    whole_grid = [(vs, log_k, log_a) for log_k in stiffness.starts() for vs in VS_GRID]
    if not refits or not threads(refits[0]):
        refits = sorted([*refits, *search(whole_grid, 2)], key=lambda fitted: float(fitted.cost))
    if not threads(refits[0]):
        # A contact that creeps to its first edges with every element stuck crosses them at
        # times its stiffness sets: on seed 2065's case 102 (vs 0.0043, Fs 1.8·Fc, 4 096
        # counts) a stiffness 1.8 % off the truth's missed them by 43 cycles at every vs,
        # and the grid's best went on to a fit 36 cycles off, vs written 5.6× the truth.
        # The grid again with the stiffness free, each point's start placed on the first
        # edge, threaded them at the vs next to the truth's.
        loose = search(whole_grid, 2, stiffness_free=True)
        refits = sorted([*refits, *loose], key=lambda fitted: float(fitted.cost))

    def shape_freed(start: Any, joint: bool) -> Any:
        """`start` refitted with δ free as well, from the δ held (and with `joint` the twins,
        each its own start)."""
        held = min(max(held_shape, PLAUSIBLE_SHAPES[0]), PLAUSIBLE_SHAPES[1])
        x0 = np.append(start.whole[:shape_at], held)
        return fit(x0, list(range(lower.size)), REFINE_EVALUATIONS, REFINE_TOLERANCE, joint)

    def shape_scanned(start: Any, joint: bool) -> ShapeScan:
        """δ scanned along SHAPE_GRID from `start`, a fit at the δ held (and with `joint` the
        twins, each its own start): at each δ the rest refitted from its neighbour's fit."""
        base = start.whole[:shape_at]
        free = list(range(shape_at if joint else len(NAMES)))

        def refit(shape: float, x: np.ndarray, budget: int) -> Any:
            x0 = np.append(base, shape)
            x0[: x.size] = x
            return fit(x0, free, budget, REFINE_TOLERANCE, joint)

        return scan_shapes(refit, held_shape, start, lambda b: _edges_allow(b, trace.period))

    # δ is freed where the edges reject the one held: the load accelerates through vs after
    # breakaway, and how fast is the curve's shape, which a coarse encoder's staircase (its
    # slow levels stuck) leaves at the paper's 2.
    fitted_with = contradicting = 0
    if twins:
        # the twins with the first ramp's two refits: each twin's start placed, then all
        # free; kept where they thread every ramp's edges
        joint, everything = [], list(range(shape_at))
        for alone in refits[:2]:
            placed = fit(alone.whole, starts_at[1:], GRID_EVALUATIONS, GRID_TOLERANCE, True)
            joint.append(fit(placed.whole, everything, REFINE_EVALUATIONS, REFINE_TOLERANCE, True))
        joint.sort(key=lambda fitted: float(fitted.cost))
        if threads(joint[0]):
            refits, fitted_with = joint, twins
        elif threads(refits[0]):
            # the ramp threaded alone, not with its twins. (Scanning δ jointly there, on a
            # truth of δ 0.69 read 0.68 by the staircase, threaded all three at δ 0.98 with
            # Fs 2.5 % low inside ±1 %: the contradiction is reported, not fitted away.)
            contradicting = twins
    best = refits[0]
    freed: Any = None
    scan: ShapeScan | None = None
    if not threads(best):
        # Nor does a fit that threads no edges at the δ held say that no contact does: on a
        # truth of δ 3.44 held at 2 (seed 2058, 4 096 counts) the fit missed by 4 cycles and
        # wrote vs 2.4× the truth, Fs and vs not determined; freed from there, δ crept to
        # 2.4 in a whole refit's budget, still missing by 2.5 cycles. δ is scanned, with the
        # twins where they ran (alone, that truth's ramp threaded at δ 4 with vs 20 % high
        # and its twin not; jointly, vs within 4 %), else or failing that alone. The δ
        # scanned stands where it threads the edges and its interval leaves out the δ
        # held: on a 65 536-count contact whose fit at 2 had not found the valley, a scan
        # threaded at 0.5 with every δ from 0.5 to 4 standing, Fs and vs not determined,
        # and written, its δ took the staircase's Fs 37 % high.
        for start, jointly in ([(joint[0], True)] if twins else []) + [(best, False)]:
            scanned = shape_scanned(start, jointly)
            low, high = scanned.interval
            if threads(scanned.best) and not low <= held_shape <= high:
                scan, freed = scanned, scanned.best
                fitted_with, contradicting = (twins, 0) if jointly else (0, twins)
                break
    else:
        # From a fit that threads at the δ held: held at 2, three of seed 2056's 15 GMS
        # truths at 4 096 counts (δ 0.65, 1.73, 3.33) had vs written 21-35 % off and the
        # observer 2.6-3.2x the exact one's error; freed, vs within 4 % and the observer
        # within 1.6x. Taken only where the edges reject the δ held (a profile likelihood's
        # bound at 95 %), as the LuGre ramps' scan keeps its δ.
        tried = shape_freed(best, fitted_with > 0)
        if not _edges_allow(tried, trace.period)(best):
            freed = tried
    shape_interval = None
    if freed is not None:
        best, refits = freed, [freed]
        exponent = float(freed.whole[shape_at])
        if scan is not None:  # the δ the scan's edges allow, and the fits there
            shape_interval = hull(scan.interval, shape_floor(exponent))
            refits += [f for _, f in scan.standing if f is not freed]
        else:
            spread = Z95 * _edge_spread(freed, trace)[0][shape_at]
            low, high = hull((exponent - spread, exponent + spread), shape_floor(exponent))
            shape_interval = (max(low, PLAUSIBLE_SHAPES[0]), min(high, PLAUSIBLE_SHAPES[1]))
    threaded = threads(best)
    sd, rms = _edge_spread(best, trace)
    allowed = _edges_allow(best, trace.period)
    values = [best.whole] + [r.whole for r in refits[1:] if allowed(r)]
    coarse = coarseness(rad_per_count)
    interval = intervals(best.whole, values, sd, (lower, upper), threaded, coarse)
    if shape_interval is not None:
        interval[SHAPE] = shape_interval
    fs, vs, log_k, _, log_a = (float(v) for v in best.whole[: len(NAMES)])
    return BreakawayFit(
        fs,
        vs,
        10.0**log_k,
        int(trace.u.size),
        interval,
        rms,
        threaded,
        evaluations,
        exponent=exponent,
        attraction=10.0**log_a,
        companions=fitted_with,
        contradicting=contradicting,
    )


def intervals(
    best: np.ndarray,
    values: list[np.ndarray],
    sd: np.ndarray,
    searched: tuple[np.ndarray, np.ndarray],
    threaded: bool = True,
    coarse: float = 1.0,
) -> dict[str, tuple[float, float]]:
    """Each parameter's 95 % interval from the best fit (NAMES' vector), the fits the edges
    allow beside it (`values`, the best among them) and the Jacobian's standard deviations:
    spanning them all ±Z95·sd, and no narrower than what one ramp cannot show
    (GMS_MODEL_SHARE, MODEL_LOG_STIFFNESS, MODEL_LOG_ATTRACTION), inside the bounds
    `searched` (a parameter the edges barely see has a Jacobian's spread of many decades:
    the range searched is all the fit can vouch for). Where the fit did not thread the
    edges, those bounds, not a tight lie. The stiffness's and attraction's in their own
    units (fitted as log10). `coarse` (coarseness): the Fs, vs and attraction floors' scale
    on a coarser encoder than FLOORS_COUNTS."""
    floor = {
        "fs": coarse * GMS_MODEL_SHARE["fs"] * best[0],
        "vs": coarse * GMS_MODEL_SHARE["vs"] * best[1],
        "stiffness": MODEL_LOG_STIFFNESS,
        "attraction": coarse * MODEL_LOG_ATTRACTION,
    }
    out = {}
    for k, name in enumerate(NAMES):
        if name == "start":
            continue
        lo, hi = float(searched[0][k]), float(searched[1][k])
        if threaded:
            column = [float(v[k]) for v in values]
            lo = max(min(min(column) - Z95 * sd[k], best[k] - floor[name]), lo)
            hi = min(max(max(column) + Z95 * sd[k], best[k] + floor[name]), hi)
        logged = name in ("stiffness", "attraction")
        out[name] = (_exp10(lo), _exp10(hi)) if logged else (float(lo), float(hi))
    return out


def climb_stiffness(
    path: Path, rad_per_count: float, fc: float, elements: int, travel_counts: int = 12
) -> float | None:
    """Each element's stiffness from the ramp's climb below Fc, where every equal element is
    stuck and the load follows the command at 1/(N·k): the commands at the first and last
    count edges crossed there, over the counts between. None where the climb crosses fewer
    than two edges (a stiff contact at a coarse encoder)."""
    try:  # the whole ramp, from its first command: its first travel_counts edges
        trace = BreakawayTrace.load(path, rad_per_count, fc, 0.0, travel_counts)
    except ValueError:  # moved too few counts
        return None
    commands = trace.u[trace.edge_times.astype(int)]
    below = commands < fc
    climbed = int(np.argmin(below)) if not below.all() else below.size  # edges before Fc
    if climbed < 2:
        return None
    counts = float(trace.levels[climbed - 1] - trace.levels[0])
    return float(commands[climbed - 1] - commands[0]) / (counts * rad_per_count) / elements
