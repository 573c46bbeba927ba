"""Friction identification from recorded experiments: the staircase's levels and the static
curve fitted to them.

- The staircase (closed-loop velocity levels): at each level, after it settles, the mean
  velocity from the encoder's own edges (the time between the first and the last count
  change, exact to a cycle whatever the encoder's resolution) and the mean command. In steady
  state b·(u − F(v)) = B·v, so F(v) = u − (B/b)·v; the static curve
  F(v) = sign(v)·(Fc + (Fs − Fc)·exp(−(v/vs)²)) + σ2·v is fitted by bounded least squares
  (scipy), both directions together and each alone, with 95 % intervals from the Jacobian and
  a hold-out error (every third level left out of the fit and predicted).

The contact's first motion and presliding stiffness: rtctl.offline.identify_contact.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple, TypeVar

import numpy as np
from scipy.optimize import least_squares
from scipy.stats import f as f_distribution
from scipy.stats import t as student_t

from rtctl.telemetry import topics
from rtctl.telemetry.mcap_columns import json_objects, numeric_columns, read_topic_bytes

Z95 = 1.959964


@dataclass(frozen=True)
class Level:
    target: float  # the level asked for, rad/s
    velocity: float  # measured from the encoder's edges over the averaging window
    command: float  # mean command over the same window
    counts: int  # count changes in the window
    seconds: float
    # the window's second half less its first, relative to the whole window's: its mean
    # velocity's and its mean command's (a level still settling drifts between them)
    drift_velocity: float = 0.0
    drift_command: float = 0.0
    # count changes against the target's direction: the load went back (an encoder's count
    # goes back only where the shaft does), so its velocity, and the friction with it,
    # changed sign within the level
    reversals: int = 0


def read_columns(path: Path) -> tuple[dict[str, np.ndarray], list[dict[str, Any]]]:
    """An experiment's control columns (t, reference, u, position, status) and its events."""
    raw = read_topic_bytes(path, (topics.CONTROL, topics.EVENTS))
    control = numeric_columns(raw[topics.CONTROL], ("t", "reference", "u", "position", "status"))
    return control, json_objects(raw[topics.EVENTS])


def staircase_levels(
    path: Path,
    levels: tuple[float, ...],
    dwell_s: tuple[float, ...],
    settle_s: float,
    rad_per_count: float,
) -> list[Level]:
    c, _ = read_columns(path)
    return levels_of(c, levels, dwell_s, settle_s, rad_per_count)


def levels_of(
    c: dict[str, np.ndarray],
    levels: tuple[float, ...],
    dwell_s: tuple[float, ...],
    settle_s: float,
    rad_per_count: float,
) -> list[Level]:
    """The staircase's levels from its run's columns (t, u, position), each from its window
    past `settle_s`; a level whose window holds under two samples is left out."""
    t, u, position = c["t"], c["u"], c["position"]
    counts = np.round(position / rad_per_count).astype(np.int64)
    out = []
    start = 0.0
    for target, dwell in zip(levels, dwell_s, strict=True):
        lo, hi = start + settle_s, start + dwell
        start += dwell
        window = (t >= lo) & (t < hi)
        if window.sum() < 2:
            continue
        out.append(window_level(target, t[window], counts[window], u[window], rad_per_count))
    return out


def window_level(
    target: float, t: np.ndarray, counts: np.ndarray, u: np.ndarray, rad_per_count: float
) -> Level:
    """One level from its averaging window's samples (times, counts, commands): its mean
    velocity and command (`_edge_mean`), and how far its halves drift apart (the velocity's
    not judged where a half did not count twice)."""
    whole = _edge_mean(t, counts, u, rad_per_count)
    half = t.size // 2
    early = _edge_mean(t[:half], counts[:half], u[:half], rad_per_count)
    late = _edge_mean(t[half:], counts[half:], u[half:], rad_per_count)
    velocity, command = whole.velocity, whole.command
    counted = early.moved != 0 and late.moved != 0
    drift_v = (late.velocity - early.velocity) / velocity if velocity and counted else 0.0
    drift_u = (abs(late.command) - abs(early.command)) / abs(command) if command else 0.0
    reversals = int(np.count_nonzero(np.diff(counts) * np.sign(target) < 0))
    return Level(
        target, velocity, command, abs(whole.moved), whole.seconds, drift_v, drift_u, reversals
    )


class _EdgeMean(NamedTuple):
    moved: int  # counts, signed
    seconds: float
    velocity: float
    command: float


def _edge_mean(t: np.ndarray, counts: np.ndarray, u: np.ndarray, rad_per_count: float) -> _EdgeMean:
    """Counts moved, seconds, mean velocity and mean command between a window's first and
    last count change (a velocity exact to a cycle whatever the resolution); where the count
    changed under twice, none moved and the command is the window's mean."""
    edges = np.flatnonzero(np.diff(counts) != 0) + 1  # the samples where the count changed
    if edges.size < 2:
        seconds = float(t[-1] - t[0]) if t.size else 0.0
        return _EdgeMean(0, seconds, 0.0, float(np.mean(u)) if u.size else 0.0)
    first, last = edges[0], edges[-1]
    moved = int(counts[last] - counts[first])
    seconds = float(t[last] - t[first])
    velocity = moved * rad_per_count / seconds if seconds > 0 else 0.0
    return _EdgeMean(moved, seconds, velocity, float(np.mean(u[first:last])))


def static_curve(p: np.ndarray, v: np.ndarray, exponent: float = 2.0) -> np.ndarray:
    """sign(v)·(Fc + (Fs − Fc)·exp(−|v/vs|^δ)) + σ2·v, p = (Fc, Fs, vs, σ2)."""
    fc, fs, vs, s2 = p[:4]
    shape = np.abs(v / vs) ** exponent
    curve: np.ndarray = np.sign(v) * (fc + (fs - fc) * np.exp(-shape)) + s2 * v
    return curve


@dataclass(frozen=True)
class StaticFit:
    fc: float
    fs: float
    vs: float
    sigma2: float
    interval: dict[str, tuple[float, float]]  # 95 %
    rms: float  # of the fit's residuals
    holdout_rms: float  # predicting the levels left out
    levels: int
    exponent: float = 2.0  # the Stribeck curve's δ: the paper's 2 unless the levels ask for another
    shape: str = "held at the paper's 2"  # how δ was got

    def as_dict(self) -> dict[str, Any]:
        return {
            "fc": self.fc,
            "fs": self.fs,
            "vs": self.vs,
            "sigma2": self.sigma2,
            SHAPE: self.exponent,
            "shape": self.shape,
            "interval_95": {k: list(v) for k, v in self.interval.items()},
            "rms": self.rms,
            "holdout_rms": self.holdout_rms,
            "levels": self.levels,
        }


NAMES = ("fc", "fs", "vs", "sigma2")


def half_width(value: float, interval: tuple[float, float]) -> float:
    """An interval's half-width relative to its value (inf where it is not finite)."""
    lo, hi = interval
    if not (math.isfinite(lo) and math.isfinite(hi)) or value == 0.0:
        return math.inf
    return (hi - lo) / 2.0 / abs(value)


def _fit(
    v: np.ndarray,
    f: np.ndarray,
    fs: float | None = None,
    vs: float | None = None,
    exponent: float = 2.0,
) -> tuple[np.ndarray, np.ndarray, float]:
    """Bounded least squares of the static curve of Stribeck exponent `exponent`; with `fs`
    given, Fs is held there, and with `vs` too, vs."""
    if fs is not None and vs is not None:
        p2, half2, rms = _fit_held_both(v, f, fs, vs, exponent)
        return np.array([p2[0], fs, vs, p2[1]]), np.array([half2[0], 0.0, 0.0, half2[1]]), rms
    if fs is not None:
        p3, half3, rms = _fit_held(v, f, fs, exponent)
        return (
            np.array([p3[0], fs, p3[1], p3[2]]),
            np.array([half3[0], 0.0, half3[1], half3[2]]),
            rms,
        )
    big = float(np.max(np.abs(f))) if f.size else 1.0
    fastest = float(np.max(np.abs(v))) if v.size else 1.0
    slow = np.abs(v) < 0.3 * fastest
    guess_fc = float(np.median(np.abs(f[~slow]))) if np.any(~slow) else big
    x0 = np.array([0.8 * guess_fc, big, 0.02 * fastest + 1e-4, 0.0])
    lower = np.array([0.0, 0.0, 1e-6, 0.0])
    upper = np.array([10 * big, 10 * big, fastest, 10 * big / fastest])
    x0 = np.clip(x0, lower + 1e-12, upper - 1e-12)
    result = least_squares(
        lambda p: static_curve(p, v, exponent) - f, x0, bounds=(lower, upper), x_scale="jac"
    )
    half, rms = _half_widths(result, v.size)
    return result.x, half, rms


# the Stribeck exponent δ's name among the written values and the intervals
SHAPE = "stribeck_exponent"
SHAPE_BOUNDS = (0.2, 8.0)  # the Stribeck exponents a free fit may take
SHAPE_STARTS = (0.6, 2.0, 4.0)  # ... and where it starts from
# A free δ is taken when the F-test's p-value is below SHAPE_SIGNIFICANCE and it cuts the
# residual rms to SHAPE_GAIN of the paper's shape's or less: the levels' errors are not
# independent noise (the loop's own dynamics near vs leave small systematic misfits), so
# significance alone over-reads them; a contact of another shape misses the paper's curve by
# many times the noise.
SHAPE_SIGNIFICANCE = 0.01
SHAPE_GAIN = 0.25
# ... or where (significant still) its 95 % interval leaves the paper's 2 out and it lies this
# share of 2 away or further: a heavy-tailed contact (δ 0.6-0.8) was missed by δ = 2 only
# 2-4× as far as by its own curve, as a paper's contact can be by the loop's misfits, but the
# paper's contact's free δ lies within 5 % of 2.
SHAPE_FAR = 0.25
# What the levels cannot show of δ: the loop's own dynamics near vs bend the slow levels off
# the static curve (above), and a free δ read a contact of δ 1.39 as 2.11 inside ±1.5 %
# (seed 2052 at 4 096 counts). No interval of δ is narrower than this factor either way, the
# ramps' scan's own (breakaway_shape.SHAPE_MODEL_FACTOR).
LEVELS_SHAPE_FACTOR = 1.25
# The Stribeck exponents real contacts show run from about 0.5 to a few. A coarse encoder's
# staircase holds few levels near vs and leaves δ loose (its interval spanning thousands),
# and a value fitted with δ held is only as sure as δ: it is refitted at δ's interval ends
# inside this range, and its interval spans those refits (a curve of δ 1.1 fitted as the
# paper's 2 put Fs 8 % low inside an interval of ±0.7 %).
PLAUSIBLE_SHAPES = (0.5, 4.0)
SHAPE_MATTERS = 0.05  # a δ end within this share of the held δ moves nothing worth a refit
PROFILE_LEVEL = 0.95  # a refit at another δ stands where the data do not reject it at this

Refit = TypeVar("Refit")


def shape_profile(
    exponent: float,
    ends: tuple[float, ...],
    standing: Callable[[float], Refit | None],
    halfway: bool = True,
) -> list[Refit]:
    """The refits at δ's ends (shape_ends) the data do not reject: `standing` refits at a δ
    and returns None where the fit there is significantly worse (a profile likelihood's 95 %
    bound is inside). Where an end is rejected, with `halfway` the δ halfway to `exponent`
    (geometrically) is tried instead, so an interval reaches at least that far where the
    data allow it."""
    kept = []
    for end in ends:
        for shape in (end, math.sqrt(end * exponent)) if halfway else (end,):
            refit = standing(shape)
            if refit is not None:
                kept.append(refit)
                break
    return kept


def fits_as_well(rms_at: float, rms: float, dof: int) -> bool:
    """Whether a fit with one value held elsewhere (residual sd `rms_at`) fits the data as
    well as the best (`rms`, on `dof` degrees of freedom) within an F-test at PROFILE_LEVEL."""
    if not (math.isfinite(rms_at) and math.isfinite(rms)) or dof < 1:
        return False
    bound = 1.0 + float(f_distribution.ppf(PROFILE_LEVEL, 1, dof)) / dof
    return rms_at**2 <= rms**2 * bound


def shape_ends(exponent: float, interval: tuple[float, float] | None) -> tuple[float, ...]:
    """The Stribeck exponents a value fitted at `exponent` must also hold: the ends of δ's
    95 % interval (None where the levels were too few to fit δ: every plausible one), clipped
    to PLAUSIBLE_SHAPES, those that differ from `exponent` by SHAPE_MATTERS or more."""
    lo, hi = interval if interval is not None else (-math.inf, math.inf)
    low = max(lo, PLAUSIBLE_SHAPES[0]) if math.isfinite(lo) else PLAUSIBLE_SHAPES[0]
    high = min(hi, PLAUSIBLE_SHAPES[1]) if math.isfinite(hi) else PLAUSIBLE_SHAPES[1]
    ends = (min(low, exponent), max(high, exponent))
    return tuple(e for e in ends if abs(e / exponent - 1.0) >= SHAPE_MATTERS)


def _fit_shape(
    v: np.ndarray, f: np.ndarray, start: np.ndarray
) -> tuple[np.ndarray, np.ndarray, float, float]:
    """All four and δ free, from the δ = 2 fit `start` and δ at each of SHAPE_STARTS (the
    cost is not convex in δ: from 2 alone a fit can stop on a shoulder), the best kept: the
    parameters, their 95 % half-widths, the residual rms, and the F-test's p-value for
    δ = 2 against this fit (small: the paper's shape does not fit the levels)."""
    big = float(np.max(np.abs(f)))
    fastest = float(np.max(np.abs(v)))
    lower = np.array([0.0, 0.0, 1e-6, 0.0, SHAPE_BOUNDS[0]])
    upper = np.array([10 * big, 10 * big, fastest, 10 * big / fastest, SHAPE_BOUNDS[1]])
    result = min(
        (
            least_squares(
                lambda p: static_curve(p, v, p[4]) - f,
                np.clip(np.append(start, delta), lower + 1e-12, upper - 1e-12),
                bounds=(lower, upper),
                x_scale="jac",
            )
            for delta in SHAPE_STARTS
        ),
        key=lambda r: float(r.cost),
    )
    half, rms = _half_widths(result, v.size)
    paper = static_curve(start, v) - f
    free_ss, paper_ss = float(result.fun @ result.fun), float(paper @ paper)
    dof = v.size - 5
    if dof < 1 or free_ss <= 0.0:
        return result.x, half, rms, 0.0 if paper_ss > free_ss else 1.0
    statistic = max(0.0, (paper_ss - free_ss) / (free_ss / dof))
    return result.x, half, rms, float(f_distribution.sf(statistic, 1, dof))


# A level's mean is a closed loop's: the loop's ripple and the estimator's lag bias it by
# what its scatter does not show (the bootstrap measures that where the staircase path is
# taken, not where Fc and σ2 are fitted with the ramps' Fs held). At 4 096 counts such Fc
# came out 0.01-0.05 % off inside intervals of ±0.005-0.05 % (6 of 45 drawn truths missed,
# seed 2044), and with the staircase's middle levels averaged 2 s, not 6, 0.03-0.17 % off
# inside ±0.03-0.1 % (7 of 30, development seed 2035). No static value's interval is
# narrower than this share either way: far inside the 3 % a value is held to, so it names
# nothing uncertain.
LEVELS_FLOOR = 2.5e-3


def quantile95(dof: int) -> float:
    """The two-sided 95 % quantile of Student's t on `dof` degrees of freedom: the levels'
    scatter is estimated from a dozen or so levels beyond the parameters fitted, and the
    normal quantile (Z95) takes it as known, so its intervals are too short (on 10 degrees
    2.23 wide, not 1.96: a 4 096-count Fc fitted 1.02 normal half-widths off its truth)."""
    return float(student_t.ppf(0.975, max(1, dof)))


def _half_widths(result: Any, samples: int) -> tuple[np.ndarray, float]:
    """A least-squares result's 95 % half-widths (its standard deviations, from the
    Jacobian's covariance scaled by the residual variance, times quantile95 on the residuals'
    degrees of freedom) and its residual rms."""
    dof = max(1, samples - result.x.size)
    s2 = float(result.fun @ result.fun) / dof
    return quantile95(dof) * parameter_sd(result.jac, s2), math.sqrt(s2)


# A direction of the parameters whose singular value is under this share of the largest
# (the Jacobian's columns scaled to unit length) is one the data do not see: double precision
# squares the condition in JᵀJ, and past 1e8 its inverse is rounding.
RANK_TOLERANCE = 1e-8


def parameter_sd(jac: np.ndarray, scatter2: float) -> np.ndarray:
    """Standard deviations of a least-squares fit's parameters, from its Jacobian and the
    residuals' variance `scatter2` (the diagonal of scatter2·(JᵀJ)⁻¹), by the singular values
    of J: a parameter that moves along a direction the data do not see (RANK_TOLERANCE) is
    unbounded. Inverting a near-singular JᵀJ instead gave such a parameter a variance rounded
    to zero or below, and so a point interval: a staircase side's Fs written 1.0003 with the
    interval [1.0003, 1.0003], its truth 0.438."""
    jac = np.asarray(jac, dtype=float)
    n = jac.shape[1]
    if not np.all(np.isfinite(jac)):
        return np.full(n, math.inf)
    norms = np.linalg.norm(jac, axis=0)
    seen = norms > 0.0
    sd = np.full(n, math.inf)
    if not np.any(seen):
        return sd
    _, singular, vt = np.linalg.svd(jac[:, seen] / norms[seen], full_matrices=False)
    keep = singular > RANK_TOLERANCE * singular[0]
    variance = (vt[keep].T ** 2 / singular[keep] ** 2).sum(axis=1) * scatter2
    blind = np.any(np.abs(vt[~keep]) > math.sqrt(RANK_TOLERANCE), axis=0)
    sd[seen] = np.where(blind, math.inf, np.sqrt(variance) / norms[seen])
    return sd


HELD = 0.2  # a level whose mean velocity is this far off its target was not held
# ... or whose window's halves differ by more than this share in mean velocity or command:
# still settling. At 65 536 counts (45 drawn rigs' slow levels) every level flagged so was
# off the true curve by over 1 %, and of those not flagged one LuGre level in 277 by 3 %.
SETTLED = 0.02


def held(level: Level) -> bool:
    """The loop held the level: it moved, at the speed asked, never back, and settled (a
    level caught in stick-slip, vibrating through zero speed, or still settling after a
    reversal, averages a friction it never had). A half-window's velocity is known to a count
    in half the level's: a drift under two of those is not told from counting."""
    counted = 4.0 / level.counts if level.counts else math.inf
    return (
        level.counts >= 2
        and level.reversals == 0
        and level.velocity * level.target > 0.0
        and abs(level.velocity - level.target) <= HELD * abs(level.target)
        and abs(level.drift_velocity) <= max(SETTLED, counted)
        and abs(level.drift_command) <= SETTLED
    )


def _fit_held(
    v: np.ndarray, f: np.ndarray, fs: float, exponent: float
) -> tuple[np.ndarray, np.ndarray, float]:
    big = float(np.max(np.abs(f)))
    fastest = float(np.max(np.abs(v)))
    lower, upper = np.array([0.0, 1e-6, 0.0]), np.array([fs, fastest, 10 * big / fastest])
    x0 = np.clip(np.array([0.9 * fs, 0.1 * fastest, 0.0]), lower + 1e-12, upper - 1e-12)
    result = least_squares(
        lambda p: static_curve(np.array([p[0], fs, p[1], p[2]]), v, exponent) - f,
        x0,
        bounds=(lower, upper),
        x_scale="jac",
    )
    half, rms = _half_widths(result, v.size)
    return result.x, half, rms


def _fit_held_both(
    v: np.ndarray, f: np.ndarray, fs: float, vs: float, exponent: float
) -> tuple[np.ndarray, np.ndarray, float]:
    """Fc and σ2 with Fs and vs held (the breakaway path's): the levels the staircase
    resolved pin the Coulomb level and the slope even where they cannot pin Fs and vs."""
    big = float(np.max(np.abs(f)))
    fastest = float(np.max(np.abs(v)))
    lower, upper = np.array([0.0, 0.0]), np.array([fs, 10 * big / fastest])
    x0 = np.clip(np.array([0.9 * fs, 0.0]), lower + 1e-12, upper - 1e-12)
    result = least_squares(
        lambda p: static_curve(np.array([p[0], fs, vs, p[1]]), v, exponent) - f,
        x0,
        bounds=(lower, upper),
        x_scale="jac",
    )
    half, rms = _half_widths(result, v.size)
    return result.x, half, rms


def sliding(levels: list[Level], damping_per_gain: float) -> list[Level]:
    """The held levels that slid: a level whose mean friction is below the Coulomb + viscous
    line of its direction's fast half was caught in stick-slip (stuck, friction is whatever
    the command is, so the mean says nothing of the curve) and is left out. Each direction
    is judged on its own line (not at all under four levels): one line through both takes a
    contact 5 % softer one way for stuck that way at every speed, and at 1 024 counts, where
    only the three fastest levels a way count fast enough to be fitted, one 15 % softer one
    way lost all but two of its six and identify refused the rig."""
    moving = [lv for lv in levels if held(lv)]
    sides = [[lv for lv in moving if lv.velocity > 0], [lv for lv in moving if lv.velocity < 0]]
    kept = {id(lv) for side in sides for lv in _above_fast_line(side, damping_per_gain)}
    return [lv for lv in moving if id(lv) in kept]


def _above_fast_line(levels: list[Level], damping_per_gain: float) -> list[Level]:
    """The levels whose mean friction is not below the line through their FAST_LEVELS
    fastest's, less STICK_SLIP_MARGIN (all of them where under four: too few for a line to
    judge by). The fastest alone: a line through the faster half takes in levels still on
    the Stribeck curve where vs is large (0.032 rad/s of the default plan, for vs 0.035),
    tilts down and marks the good levels just above vs as stuck."""
    if len(levels) < 4:
        return levels
    v = np.array([abs(lv.velocity) for lv in levels])
    f = np.array([abs(lv.command - damping_per_gain * lv.velocity) for lv in levels])
    fast = np.argsort(v)[-FAST_LEVELS:]
    slope, intercept = np.polyfit(v[fast], f[fast], 1)
    floor = (intercept + slope * v) * (1.0 - STICK_SLIP_MARGIN)
    return [lv for lv, fi, fl in zip(levels, f, floor, strict=True) if fi >= fl]


STICK_SLIP_MARGIN = 0.02
# The staircase's fastest levels, far above any vs the plan allows (v_max/4 and up by
# default: over 6·vs for vs up to 0.04 rad/s), that draw the Coulomb + viscous line.
FAST_LEVELS = 3


def fit_static(
    levels: list[Level],
    damping_per_gain: float,
    fs: float | None = None,
    vs: float | None = None,
    exponent: float = 2.0,
    shape: bool = False,
) -> StaticFit:
    """The static curve through the sliding levels' friction F = u − (B/b)·v; with `fs`
    given (from breakaway, when the staircase cannot hold the lowest levels), Fs is held,
    and with `vs` too, vs (Fc and σ2 fitted alone: two parameters, so three levels do, as
    one direction of a coarse encoder's staircase has), the curve's δ held at `exponent`. With
    `shape` (and nothing held), δ is fitted too, and taken where the paper's δ = 2 fits the
    levels significantly worse (an F-test at SHAPE_SIGNIFICANCE) and either by far
    (SHAPE_GAIN) or against a free δ far from 2 (SHAPE_FAR); its interval is the free fit's
    either way."""
    moving = sliding(levels, damping_per_gain)
    v = np.array([lv.velocity for lv in moving])
    f = np.array([lv.command - damping_per_gain * lv.velocity for lv in moving])
    coulomb_only = fs is not None and vs is not None
    if v.size < (3 if coulomb_only else 5):
        raise ValueError(
            f"only {v.size} of {len(levels)} levels slid: too few for Fc and σ2"
            if coulomb_only
            else f"only {v.size} of {len(levels)} staircase levels were held: too few to fit"
        )
    p, half, rms = _fit(v, f, fs, vs, exponent)
    shape_interval: dict[str, tuple[float, float]] = {}
    how = "held at the paper's 2" if exponent == 2.0 else "held"
    if shape and fs is None and vs is None and v.size > 5:
        free, free_half, free_rms, p_value = _fit_shape(v, f, p)
        lo, hi = free[4] - free_half[4], free[4] + free_half[4]
        gain = free_rms / rms if rms > 0.0 else 1.0
        far = not lo <= 2.0 <= hi and abs(free[4] / 2.0 - 1.0) >= SHAPE_FAR
        if p_value < SHAPE_SIGNIFICANCE and (gain <= SHAPE_GAIN or far):
            p, half, rms, exponent = free[:4], free_half[:4], free_rms, float(free[4])
            how = (
                f"fitted: the paper's δ = 2 misses the levels {1 / gain:.3g}× as far "
                f"(F-test p = {p_value:.2g})"
            )
        else:
            how = (
                f"the paper's 2: a free δ fits the levels not much better (rms ×{gain:.3g}, "
                f"p = {p_value:.2g})"
            )
        # the interval written holds the δ written, and is no narrower than the curve's
        # model of the levels allows (LEVELS_SHAPE_FACTOR)
        lo = min(lo, exponent, free[4] / LEVELS_SHAPE_FACTOR)
        hi = max(hi, exponent, free[4] * LEVELS_SHAPE_FACTOR)
        shape_interval = {SHAPE: (float(lo), float(hi))}
    # hold-out: every third level (by speed, each direction) predicted by a fit without it
    order = np.argsort(np.abs(v))
    left_out = np.zeros(v.size, dtype=bool)
    left_out[order[1::3]] = True
    holdout = math.nan
    if (~left_out).sum() >= 5:
        q, _, _ = _fit(v[~left_out], f[~left_out], fs, vs, exponent)
        predicted = static_curve(q, v[left_out], exponent)
        holdout = float(np.sqrt(np.mean((predicted - f[left_out]) ** 2)))
    spans = {name: [float(p[i] - half[i]), float(p[i] + half[i])] for i, name in enumerate(NAMES)}
    if shape and fs is None and vs is None:

        def standing(end: float) -> np.ndarray | None:
            try:
                at_end, _, rms_at = _fit(v, f, None, None, end)
            except ValueError:
                return None
            return at_end if fits_as_well(rms_at, rms, v.size - len(NAMES)) else None

        ends = shape_ends(exponent, shape_interval.get(SHAPE))
        for at_end in shape_profile(exponent, ends, standing):
            for i, name in enumerate(NAMES):
                spans[name] += [float(at_end[i])] if math.isfinite(at_end[i]) else []
    # an interval the fit could not bound (a singular Jacobian) stays unbounded
    interval = {
        name: (min(span), max(span)) if all(map(math.isfinite, span[:2])) else (span[0], span[1])
        for name, span in spans.items()
    }
    for i, name in enumerate(NAMES):  # no tighter than the levels' own systematic error
        lo, hi = interval[name]
        floor = LEVELS_FLOOR * abs(float(p[i]))
        interval[name] = (min(lo, float(p[i]) - floor), max(hi, float(p[i]) + floor))
    interval.update(shape_interval)
    return StaticFit(
        float(p[0]),
        float(p[1]),
        float(p[2]),
        float(p[3]),
        interval,
        rms,
        holdout,
        v.size,
        exponent,
        how,
    )


def widened(
    fitted: StaticFit,
    refit: Callable[[float, float | None], StaticFit],
    fs_interval: tuple[float, float],
    vs_interval: tuple[float, float] | None,
    at_shape: Callable[[float], StaticFit] | None = None,
    shapes: tuple[float, ...] = (),
) -> StaticFit:
    """Fc and σ2 fitted with Fs (and vs) held are only as sure as what was held: `refit` at
    the held values' interval ends (vs None where it was free), and `at_shape` (the fit as it
    is, δ held at another value) at each of `shapes` (shape_ends), and Fc's and σ2's intervals
    made to span every refit's values. (Values, not the refits' own intervals: at an end far
    off, a held value the levels contradict, a refit's Jacobian can be near singular.)"""
    spans = {n: [*fitted.interval[n]] for n in ("fc", "sigma2")}
    refits = []
    for fs_end in fs_interval:
        for vs_end in (None,) if vs_interval is None else vs_interval:
            if not math.isfinite(fs_end) or (vs_end is not None and not math.isfinite(vs_end)):
                continue
            with contextlib.suppress(ValueError):
                refits.append(refit(fs_end, vs_end))
    if at_shape is not None:
        # the values the fit left free (a held one's interval is a point)
        free = sum(1 for lo, hi in (fitted.interval[n] for n in NAMES) if hi > lo)

        def standing(shape: float) -> StaticFit | None:
            try:
                refit_at = at_shape(shape)
            except ValueError:
                return None
            return (
                refit_at if fits_as_well(refit_at.rms, fitted.rms, fitted.levels - free) else None
            )

        refits += shape_profile(fitted.exponent, shapes, standing)
    for end in refits:
        for n, span in spans.items():
            value = float(getattr(end, n))
            span += [value] if math.isfinite(value) else []
    hulled = {n: (min(span), max(span)) for n, span in spans.items()}
    return dataclasses.replace(fitted, interval={**fitted.interval, **hulled})
