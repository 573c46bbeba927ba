"""Which fit of Fs and vs `rtctl identify` writes, and how sure it is: a pure function of the
evidence, beside the fits it chooses between.

Two paths fit Fs and vs: the staircase (all four static parameters, where it holds the slow
levels that pin Fs and vs down) and the breakaway ramps (simulated with the contact, Fc and σ2
held from the staircase: rtctl.offline.identify_breakaway). Each is tested on the experiments
it was not fitted to, with no truth needed:

- the staircase's Fs and vs predicting the ramps' count edges (what it does not determine,
  the contact's stiffness and damping and where the load started, fitted), against the
  breakaway fit's own miss;
- the breakaway's Fs and vs predicting the staircase's slow sliding levels' mean friction,
  against the staircase fit's own residuals there;
- Fc ≤ Fs for each, and Fs against the ramps: a slow ramp cannot hold a contact much beyond
  its Fs, so the command at which the load first moved, less how far the ramp rose while the
  load took up the travel that counts as moving (`overshoot`), bounds Fs from below
  (FIRST_MOTION_LOW); the load slid past the ramp's stop velocity at a command above Fc, and
  Fs/Fc is at most 2 on any plausible contact, so twice that command bounds it from above
  (SLID_HIGH): an Fs beyond is a fit run off along a direction the ramps do not see (a vs so
  small that Fs hardly acts), not a measurement. Where no path stands, the Fs written is kept
  inside those bounds (an observer handed an Fs several times what the rig needs to slide
  fights the loop), flagged.

A path that predicts the other's experiments within REJECT_RATIO of the other's own error
stands; of two that stand, the staircase is preferred where it pins Fs down
(`choose_static_path`), the other's values widen the intervals (they disagree by what the
model does not capture); of one, it is taken and the other's rejection reported; of none,
the preferred is taken unless the other predicts REJECT_RATIO times better or the ramps
make the preferred's Fs impossible and not the other's, Fs and vs are written as not
determined, the intervals span both, and Fs's what the ramps allow.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from rtctl.offline.identify_fit import Level, StaticFit, fit_static, half_width

MIN_COUNT_RATE = 25.0  # counts/s: a slower level is not held smoothly on counts alone
FS_HALF_WIDTH = 0.03  # the staircase's Fs is taken when its 95 % half-width is within this share
REJECT_RATIO = 3.0  # a prediction this many times worse than the other path's own fit: rejected
FIRST_MOTION_LOW = 1.0 / 1.05  # Fs below this share of the first motion's command: rejected
SLID_HIGH = 2.0  # ... and above this multiple of the command at which the load slid
# A path's Fs and vs predict the other's experiments free inside their 95 % intervals (what a
# path says is its value up to that), but no further than this share of the value: a fit
# that pinned nothing (vs 1 rad/s, the bound searched, its interval ±6·10⁴×) would predict
# anything and stand.
BENEFIT_SHARE = 0.5


def benefit(value: float, interval: tuple[float, float]) -> tuple[float, float] | None:
    """Where a path's value is tested: its 95 % interval, within ±BENEFIT_SHARE of the value
    (so a positive value's range stays positive); None where that leaves nothing to move in
    (an interval not finite, or empty there): the value is tested as it is."""
    lo, hi = interval
    if not (math.isfinite(lo) and math.isfinite(hi) and math.isfinite(value)):
        return None
    reach = BENEFIT_SHARE * abs(value)
    lo, hi = max(lo, value - reach), min(hi, value + reach)
    return (lo, hi) if hi > lo else None


def overshoot(inertia: float, travel: float, ramp_rate: float) -> float:
    """How far a ramp's command can rise past Fs before the load has moved `travel` from
    breakaway: with friction at most Fs once it slides, the net force grows no slower than
    the ramp, J·ẍ ≥ r·t, so x ≥ r·t³/(6J) and the command has risen r·t ≤ (6·J·d·r²)^(1/3).
    At the default ramp (0.02/s, 1 mrad, J 0.63) 0.011: 7 % of an Fs of 0.15, which a fixed
    share of the first motion's command alone had read as a contradiction."""
    return float((6.0 * inertia * travel * ramp_rate**2) ** (1.0 / 3.0))


@dataclass(frozen=True)
class PathChoice:
    path: str  # "staircase" | "breakaway"
    slow_levels: int  # sliding levels below 2·vs the loop resolved at MIN_COUNT_RATE or more
    reason: str


def resolved(level: Level, rad_per_count: float) -> bool:
    """The level moved at MIN_COUNT_RATE counts a second or more: held smoothly on counts."""
    return abs(level.velocity) / rad_per_count >= MIN_COUNT_RATE


def choose_static_path(
    sliding: list[Level],
    static: StaticFit,
    breakaway_commands: dict[str, float],
    rad_per_count: float,
) -> PathChoice:
    """The staircase's fit unless it could not pin Fs down (fewer than two resolved sliding
    levels below 2·vs, or an Fs interval wider than FS_HALF_WIDTH) and a breakaway ramp
    moved; then the breakaway trajectories'."""
    slow = sum(
        1 for lv in sliding if abs(lv.velocity) < 2.0 * static.vs and resolved(lv, rad_per_count)
    )
    lo, hi = static.interval["fs"]
    moved = [u for u in breakaway_commands.values() if math.isfinite(u)]
    wide = (hi - lo) / 2.0 > FS_HALF_WIDTH * static.fs
    if moved and (slow < 2 or wide):
        why = (
            f"the staircase held {slow} resolved level(s) below 2·vs"
            if slow < 2
            else f"the staircase's Fs interval is wider than ±{100 * FS_HALF_WIDTH:g} %"
        )
        return PathChoice("breakaway", slow, why)
    return PathChoice("staircase", slow, "the staircase pins Fs and vs down")


@dataclass(frozen=True)
class PathEvidence:
    """One path's Fs and vs, their intervals, and how it did on the other's experiments:
    `cross` its error predicting them, `scale` the other path's own error there (None: no
    such experiment to test on)."""

    name: str
    fs: float
    vs: float
    fc: float
    interval: dict[str, tuple[float, float]]  # fs, vs
    cross: float | None
    scale: float | None
    converged: bool = True  # False: its fit spent its evaluations without settling
    first_motion: float = math.nan  # |command| at which the ramps first moved, their mean
    slid_at: float = math.nan  # |command| at which their loads slid (the ramps' peak), mean
    overshoot: float = 0.0  # how far past Fs a ramp can have got by then (`overshoot`)
    # how closely the path pins Fs, relative: the widest direction's half-width where the
    # staircase splits them (its pooled interval then spans both directions' Fs); nan: the
    # half-width of `interval`'s
    fs_share: float = math.nan

    def pins_fs_to(self) -> float:
        """The relative half-width the path pins Fs to (`fs_share`, else `interval`'s)."""
        if math.isfinite(self.fs_share):
            return self.fs_share
        return half_width(self.fs, self.interval["fs"])

    def motion_floor(self) -> float:
        """The least Fs the ramps' first motion allows (nan where none moved)."""
        return FIRST_MOTION_LOW * (self.first_motion - self.overshoot)

    def verdict(self) -> str | None:
        """Why the path is rejected, or None where it stands."""
        impossible = self.impossible()
        if impossible is not None:
            return impossible
        if self.cross is None or self.scale is None:
            return None
        if not math.isfinite(self.cross) or self.cross > REJECT_RATIO * self.scale:
            return f"more than {REJECT_RATIO:g}× the other experiments' own error"
        return None

    def impossible(self) -> str | None:
        """Why the path's Fs cannot be the contact's (below Fc, below the ramps' first
        motion, far above where they slid), or None."""
        if self.fs < self.fc:
            return f"its Fs {self.fs:.4g} is below Fc {self.fc:.4g}"
        moved = self.first_motion
        if math.isfinite(moved) and self.fs < self.motion_floor():
            return (
                f"its Fs {self.fs:.4g} is below the command the ramps first moved at, "
                f"{moved:.4g}, less the ramp's rise while the load took up its travel, "
                f"{self.overshoot:.2g}"
            )
        slid = self.slid_at
        if math.isfinite(slid) and self.fs > SLID_HIGH * slid:
            return (
                f"its Fs {self.fs:.4g} is over {SLID_HIGH:g}× the command the ramps' loads "
                f"slid at, {slid:.4g}"
            )
        return None

    def ratio(self) -> float:
        if self.cross is None or self.scale is None or self.scale <= 0.0:
            return math.nan
        return self.cross / self.scale


@dataclass(frozen=True)
class Decision:
    path: str
    fs: float
    vs: float
    interval: dict[str, tuple[float, float]]  # fs, vs: 95 %, model error included
    determined: bool  # False: the experiments contradict each other on Fs and vs
    findings: tuple[str, ...]  # what each path predicted, what was rejected, and why
    vs_path: str = ""  # the path vs was taken from, where not `path` (`_sharpest_vs`)


def _ramp_bounds(path: PathEvidence) -> tuple[float, float]:
    """The least and the most Fs the ramps allow (nan where they did not move): their first
    motion's floor (not below Fc) and SLID_HIGH times where their loads slid."""
    floor = max(path.motion_floor(), path.fc) if math.isfinite(path.first_motion) else math.nan
    return floor, SLID_HIGH * path.slid_at


def hull(*intervals: tuple[float, float]) -> tuple[float, float]:
    """The smallest interval holding every one given. An end that is not finite is
    unbounded (a fit's Jacobian that could not bound a value, NaN where it was singular):
    leaving that interval out wrote a ramp's Fs of interval (−∞, ∞) as the point [Fs, Fs],
    14 % off the truth."""
    if not intervals:
        return (math.nan, math.nan)
    lows = [-math.inf if math.isnan(lo) else lo for lo, _ in intervals]
    highs = [math.inf if math.isnan(hi) else hi for _, hi in intervals]
    return (min(lows), max(highs))


def decide(preferred: PathChoice, paths: dict[str, PathEvidence]) -> Decision:
    """The written Fs and vs: `preferred` (choose_static_path) where it stands, else the path
    that stands, else the preferred one (or a far better predictor), flagged; the intervals
    span every path that stands (their disagreement is model error), or all of them where
    none does."""
    findings = []
    standing = {}
    for name, p in paths.items():
        why = p.verdict()
        said = (
            "not tested (no experiment of the other kind)"
            if p.cross is None
            else (f"predicts the other experiments {p.ratio():.3g}× its own error there")
        )
        stands = "stands" if why is None else f"rejected: {why}"
        findings.append(f"{name}: Fs {p.fs:.4g}, vs {p.vs:.4g}; {said}; {stands}")
        if why is None:
            standing[name] = p
    if preferred.path in standing:
        chosen, determined = standing[preferred.path], True
        sharper = _sharpest_fs(chosen, standing)
        if sharper is not chosen:
            findings.append(
                f"{sharper.name} taken: both stand, and the {chosen.name}'s Fs interval (±"
                f"{100 * chosen.pins_fs_to():.2g} %) is wider than ±{100 * FS_HALF_WIDTH:g} %, "
                f"its own (±{100 * sharper.pins_fs_to():.2g} %) the narrower"
            )
            chosen = sharper
    elif standing:
        chosen, determined = next(iter(standing.values())), True
        findings.append(f"{chosen.name} taken: the path preferred ({preferred.path}) was rejected")
    else:
        # a path whose Fs the ramps make impossible is written only where every path's is;
        # of the rest, the preferred path's values unless another predicts better by
        # REJECT_RATIO or more: both rejected, which is the better is decided by no more than
        # that (at 65 536 counts a staircase 1 % off in Fs and a breakaway fit 60 % off in vs
        # predicted each other 23× and 20× their own errors)
        possible = {n: p for n, p in paths.items() if p.impossible() is None} or paths
        chosen = min(
            possible.values(), key=lambda p: p.ratio() if math.isfinite(p.ratio()) else math.inf
        )
        own = possible.get(preferred.path)
        if own is not None and own.ratio() <= REJECT_RATIO * chosen.ratio():
            chosen = own
        determined = False
        findings.append(
            "the experiments contradict each other: Fs and vs not determined; "
            f"{chosen.name}'s written, the intervals span every path"
        )
    if determined and not chosen.converged:
        determined = False
        findings.append(
            f"{chosen.name}'s fit did not converge: Fs and vs not determined, the intervals "
            "span the range searched"
        )
    vs_from = _sharpest_vs(chosen, standing) if determined else chosen
    if vs_from is not chosen:
        findings.append(
            f"vs from the {vs_from.name} path ({vs_from.vs:.4g}, not {chosen.vs:.4g}): both "
            "stand, and its vs interval is the narrower"
        )
    fs = chosen.fs
    floor, ceiling = _ramp_bounds(chosen)
    if not determined:
        if math.isfinite(floor):
            fs = max(fs, floor)
        if math.isfinite(ceiling):
            fs = min(fs, ceiling)
        if fs != chosen.fs:
            findings.append(
                f"Fs written {fs:.4g}, not {chosen.fs:.4g}: kept within what the ramps allow "
                f"(first motion at {chosen.first_motion:.4g}, sliding at {chosen.slid_at:.4g})"
            )
    spanned = standing.values() if determined else paths.values()
    interval = {
        name: hull(
            *(p.interval[name] for p in spanned),
            *((getattr(p, name), getattr(p, name)) for p in spanned),
        )
        for name in ("fs", "vs")
    }
    if not determined:
        # the widest honest interval: every path's, and what the ramps allow (an Fs no
        # path found is still inside their bounds: at 1 024 counts both paths missed Fs
        # on half the truths flagged, by up to 47 %)
        bounds = [fs, *(b for b in (floor, ceiling) if math.isfinite(b))]
        interval["fs"] = hull(interval["fs"], (min(bounds), max(bounds)))
    vs_path = "" if vs_from is chosen else vs_from.name
    return Decision(chosen.name, fs, vs_from.vs, interval, determined, tuple(findings), vs_path)


def _sharpest_fs(chosen: PathEvidence, standing: dict[str, PathEvidence]) -> PathEvidence:
    """The path written where the staircase is preferred and stands: the breakaway path
    where the staircase's Fs interval, widened by its bias (identify_bootstrap), no longer
    pins Fs down (half-width beyond FS_HALF_WIDTH, the share it was preferred for) and the
    ramps' stands narrower (relative to its value); else `chosen`. On a soft asymmetric
    contact (σ0 339, seed 2052 at 4 096 counts) the staircase stood with Fs 4 % low, where
    the ramps' Fs is within a cycle's timing of the truth. Where the staircase's interval
    is within that share it is kept even beside sharper ramps: at 65 536 counts the ramps'
    Fs held moved σ2, refitted on the levels, from −4.0 to −15.4 % on a contact of δ 0.52.
    A staircase that splits the directions is judged by each direction's interval: its
    pooled one spans both directions' Fs (±6.9 % on a contact whose Fs differ by 9 %, each
    direction's pinned)."""
    ramps = standing.get("breakaway")
    if chosen.name != "staircase" or ramps is None:
        return chosen
    ours, theirs = chosen.pins_fs_to(), ramps.pins_fs_to()
    return ramps if ours > FS_HALF_WIDTH and theirs < ours else chosen


def _sharpest_vs(chosen: PathEvidence, standing: dict[str, PathEvidence]) -> PathEvidence:
    """The path vs is written from: where the breakaway path is written and the staircase
    stands too with a narrower vs interval (relative to its value), the staircase; else
    `chosen`. Both are consistent with every experiment, and the one that pins vs down is
    the one whose data see it: on a coarse encoder the breakaway path is taken for its Fs,
    but where vs is large the staircase's levels just above it see the Stribeck curve that
    the ramps' edges, a few counts past breakaway, hardly do (dev seed 2030 at 4 096 counts:
    vs within 15 % on 24 → 28 of 45 truths, none worse). The staircase written is not
    given the ramps' vs: its curve is fitted whole, and it was preferred for pinning vs."""
    stair = standing.get("staircase")
    if chosen.name != "breakaway" or stair is None:
        return chosen
    ours, theirs = (half_width(p.vs, p.interval["vs"]) for p in (stair, chosen))
    return stair if ours < theirs else chosen


def with_staircase_vs(
    decision: Decision, levels: list[Level], damping_per_gain: float, exponent: float
) -> Decision:
    """Where the ramps' Fs is written with the staircase's vs (`_sharpest_vs`), vs refitted
    on the staircase's levels with Fs held at the ramps': the staircase's own vs belongs to
    its own Fs, and Fs and vs trade off along the levels (a lower peak is reached by a
    slower decay), so the pair written from two fits was neither's curve. On a contact of
    δ 0.52 at 4 096 counts (seed 2059) the ramps' Fs 0.4 % high beside the staircase's vs
    13 % low tracked 2.1× the exact observer's mse; vs refitted, 3 % low, 0.80×. A refitted
    vs outside every standing path's interval is one the experiments do not allow (the
    levels and the ramps' Fs then disagree): the staircase's own is kept."""
    if decision.vs_path != "staircase":
        return decision
    given = fit_static(levels, damping_per_gain, decision.fs, None, exponent).vs
    lo, hi = decision.interval["vs"]
    if not lo <= given <= hi:
        return decision
    return dataclasses.replace(
        decision,
        vs=given,
        findings=(
            *decision.findings,
            f"vs {given:.4g}: the staircase's levels refitted with the ramps' Fs "
            f"{decision.fs:.4g} held (its own fit's vs {decision.vs:.4g} is at its own Fs)",
        ),
    )
