"""Whether the rig's friction differs by direction, and each direction's Fc and Fs where it
does: a real contact's levels are seldom the same both ways (seals, preload, a worn side).

Each direction's staircase levels are fitted alone (mirrored to positive): Fc and σ2 with Fs
and vs held where the staircase cannot pin Fs down (the breakaway path), the whole curve
where it can; each direction's Fs is its own breakaway ramp's on the breakaway path. Where the
two directions' Fc or Fs intervals do not overlap, the contact is asymmetric beyond what the
data can blur, and both directions are written (`fc`, `fs` the positive's; `fc_negative`,
`fs_negative`); otherwise the pooled fit, which uses every level, is written alone.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass

from rtctl.app.identify_precision import NOT_DETERMINED
from rtctl.offline import identify_fit as fit
from rtctl.offline.identify_breakaway import BreakawayFit
from rtctl.offline.identify_decide import Decision, hull, resolved

# direction → its breakaway ramp's experiment, and the sign of its velocities
DIRECTIONS = {"positive": ("breakaway+", 1.0), "negative": ("breakaway-", -1.0)}
RAMP_SIGN = {ramp: sign for ramp, sign in DIRECTIONS.values()}
COMPARED = ("fc", "fs")
# Sides closer than this share are written as one: the intervals carry the levels' noise, not
# every systematic error of a fit, and a difference this small is not worth a parameter.
MIN_DIFFERENCE = 0.02


@dataclass(frozen=True)
class Side:
    fc: float
    fs: float
    interval: dict[str, tuple[float, float]]  # fc, fs: 95 %
    how: dict[str, str]  # fc, fs: how each was got


def mirrored(levels: list[fit.Level], sign: float) -> list[fit.Level]:
    """One direction's levels, as if positive."""
    return [
        dataclasses.replace(
            lv, target=abs(lv.target), velocity=sign * lv.velocity, command=sign * lv.command
        )
        for lv in levels
        if lv.target * sign > 0
    ]


def coulomb_sides(
    levels: list[fit.Level], damping_per_gain: float, q: float, pooled: fit.StaticFit
) -> dict[str, fit.StaticFit]:
    """Each direction's fit of Fc (and σ2) to its resolved levels with the pooled fit's Fs,
    vs and δ held (the values the breakaway ramps hold while their Fs is fitted); a
    direction too thin to fit is left out."""
    out = {}
    for name, (_, sign) in DIRECTIONS.items():
        own = [lv for lv in mirrored(levels, sign) if resolved(lv, q)]
        with contextlib.suppress(ValueError):
            out[name] = fit.fit_static(own, damping_per_gain, pooled.fs, pooled.vs, pooled.exponent)
    return out


def disjoint(a: tuple[float, float], b: tuple[float, float]) -> bool:
    finite = all(math.isfinite(x) for x in (*a, *b))
    return finite and (a[1] < b[0] or b[1] < a[0])


def sides(
    levels: list[fit.Level],
    damping_per_gain: float,
    q: float,
    decision: Decision,
    ramps: dict[str, BreakawayFit],
    exponent: float,
    whole: dict[str, fit.StaticFit],
    pooled_fs: float,
    ramps_rejected: bool = False,
) -> dict[str, Side]:
    """Each direction's Fc and Fs, by the path the decision took (δ held at the pooled
    fit's): on the staircase path its whole curve (`whole`, per_direction's), its Fs where
    that direction's levels pin it down (`_pinned_or_not`). Where the other experiments
    rejected the ramps' path (`ramps_rejected`), no side takes its Fs from a ramp: a GMS
    contact's negative side, loose on its levels, was written with its ramp's Fs 0.305
    inside ±1 %, its truth 0.390, the ramps' path rejected at 266× the levels' own error
    (seed 2059, 65 536 counts)."""
    if decision.path == "staircase" and ramps_rejected:
        ramps = {}
    out = {}
    for name, (ramp_name, sign) in DIRECTIONS.items():
        own = mirrored(levels, sign)
        ramp = ramps.get(ramp_name)
        try:
            if decision.path == "breakaway" and ramp is not None:
                refit = _coulomb_refit(
                    [lv for lv in own if resolved(lv, q)], damping_per_gain, decision.vs, exponent
                )
                side = fit.widened(
                    refit(ramp.fs, decision.vs),
                    refit,
                    ramp.interval["fs"],
                    decision.interval["vs"],
                )
                out[name] = Side(
                    side.fc,
                    ramp.fs,
                    {"fc": side.interval["fc"], "fs": ramp.interval["fs"]},
                    {
                        "fc": f"fitted to the {name} levels, Fs held at the {ramp_name} ramp's",
                        "fs": f"from the {ramp_name} ramp's trajectory, simulated",
                    },
                )
            elif name in whole:
                own_side = _staircase_side(name, whole[name])
                out[name] = (
                    _without_ramp(own_side, ramp_name, decision)
                    if decision.path == "breakaway"
                    else _pinned_or_not(own_side, ramp, ramp_name, pooled_fs)
                )
        except ValueError:
            continue
    return out


def undetermined(found: dict[str, Side], span: tuple[float, float]) -> dict[str, Side]:
    """Each direction's Fs where the experiments contradict each other (the decision not
    determined): no surer than the paths' `span` (the decision's Fs interval), said so. A
    staircase side's own interval, kept, wrote a direction's Fs 40 % low within ±0.1 % on
    three truths of seed 2037 at 1 024 counts."""
    out = {}
    for name, side in found.items():
        how = side.how["fs"]
        if not how.startswith(NOT_DETERMINED):
            how = f"{NOT_DETERMINED} (the experiments contradict each other); written: {how}"
        interval = {**side.interval, "fs": hull(side.interval["fs"], span)}
        out[name] = Side(side.fc, side.fs, interval, {**side.how, "fs": how})
    return out


# A direction's Fs whose 95 % half-width is over this share of it is not pinned down (a
# drawn rig's negative staircase Fs came out 1.72 ± 780, 3.5× the truth).
LOOSE_SHARE = 0.5


def _pinned(value: float, interval: tuple[float, float]) -> bool:
    return fit.half_width(value, interval) <= LOOSE_SHARE


def _pinned_or_not(side: Side, ramp: BreakawayFit | None, ramp_name: str, pooled: float) -> Side:
    """The staircase's side; where its own levels leave its Fs loose (LOOSE_SHARE), its
    ramp's Fs where that is pinned, else the pooled curve's Fs, said to be not determined,
    the interval the loose one from the side's Fc up."""
    loose = side.interval["fs"]
    if _pinned(side.fs, loose):
        return side
    lo, hi = loose
    said = f"that direction's levels leave it loose, [{lo:.3g}, {hi:.3g}]"
    if ramp is not None and _pinned(ramp.fs, ramp.interval["fs"]):
        how = f"from the {ramp_name} ramp's trajectory, simulated ({said})"
        return Side(
            side.fc, ramp.fs, {**side.interval, "fs": ramp.interval["fs"]}, {**side.how, "fs": how}
        )
    how = f"{NOT_DETERMINED} ({said}); written: the pooled curve's"
    fs = max(pooled, side.fc)
    interval = (side.fc, max(hi, fs) if math.isfinite(hi) else math.inf)
    return Side(side.fc, fs, {**side.interval, "fs": interval}, {**side.how, "fs": how})


def _without_ramp(side: Side, ramp_name: str, decision: Decision) -> Side:
    """A direction whose ramp moved too few counts to fit, on the breakaway path (the
    staircase does not pin Fs down, or the other experiments rejected its Fs): its Fs is not
    determined. Written: the decision's, with an interval from the side's Fc up to the
    farther of its levels' and the decision's ends. Its levels' own interval, kept, wrote
    two 1 024-count truths' Fs 12 % and 19 % low within ±1.3 % and ±0.7 % (seed 2046): with
    no level resolved near vs, a fit through the levels puts Fs at Fc."""
    lo, hi = side.interval["fs"]
    fs = max(decision.fs, side.fc)
    interval = (min(side.fc, lo), max(hi, decision.interval["fs"][1], fs))
    how = (
        f"{NOT_DETERMINED} (the {ramp_name} ramp moved too few counts to fit, and on the "
        f"breakaway path that direction's levels, [{lo:.3g}, {hi:.3g}], do not pin it down); "
        "written: the breakaway decision's"
    )
    return Side(side.fc, fs, {**side.interval, "fs": interval}, {**side.how, "fs": how})


def _staircase_side(name: str, side: fit.StaticFit) -> Side:
    interval = {n: side.interval[n] for n in COMPARED}
    how = {n: f"fitted to the {name} levels" for n in COMPARED}
    return Side(side.fc, side.fs, interval, how)


def staircase_split(whole: dict[str, fit.StaticFit]) -> bool:
    """The staircase's own fits of each direction differ beyond their intervals: where it
    resolves the slow levels (a fine encoder) each direction's curve is known apart, before
    any ramp is fitted."""
    return bool(differing({name: _staircase_side(name, side) for name, side in whole.items()}))


def ramp_curves(
    static: fit.StaticFit,
    whole: dict[str, fit.StaticFit],
    fc_of: dict[str, float],
    split: bool,
) -> dict[str, fit.StaticFit]:
    """The static curve each breakaway ramp is fitted with and predicted from: its
    direction's own (`whole`) where the staircase splits the directions (`split`,
    staircase_split's of the staircase's own fits; a ramp predicted from the pooled curve of
    an asymmetric contact misses by the difference, and its fit puts that into vs); else the
    pooled one with the ramp's Fc (`fc_of`, coulomb_sides')."""
    out = {}
    for name, (ramp, _) in DIRECTIONS.items():
        if split and name in whole:
            out[ramp] = whole[name]
        else:
            out[ramp] = dataclasses.replace(static, fc=fc_of.get(ramp, static.fc))
    return out


def combined(static: fit.StaticFit, whole: dict[str, fit.StaticFit]) -> fit.StaticFit:
    """vs and σ2 as each direction's fit (`whole`) has them, combined by inverse variance,
    in place of the pooled fit's (one curve through both directions' levels, biased by their
    difference where the staircase splits them);
    the interval at least spans both directions' values (their difference is model error
    too). A value whose directions' intervals are not finite is kept as `static` has it."""
    values: dict[str, float] = {}
    interval = dict(static.interval)
    for n in ("vs", "sigma2"):
        points = [getattr(side, n) for side in whole.values()]
        sds = [(s.interval[n][1] - s.interval[n][0]) / (2.0 * fit.Z95) for s in whole.values()]
        if not sds or not all(math.isfinite(sd) and sd > 0.0 for sd in sds):
            continue
        weights = [1.0 / sd**2 for sd in sds]
        mean = sum(w * x for w, x in zip(weights, points, strict=True)) / sum(weights)
        half = max(fit.Z95 / math.sqrt(sum(weights)), (max(points) - min(points)) / 2.0)
        values[n] = mean
        interval[n] = (mean - half, mean + half)
    return dataclasses.replace(
        static,
        vs=values.get("vs", static.vs),
        sigma2=values.get("sigma2", static.sigma2),
        interval=interval,
    )


def _coulomb_refit(
    levels: list[fit.Level], damping_per_gain: float, vs: float, exponent: float
) -> Callable[[float, float | None], fit.StaticFit]:
    """Fc and σ2 through these levels with Fs, vs (default `vs`) and δ held."""
    return lambda fs, vs_end: fit.fit_static(
        levels, damping_per_gain, fs, vs if vs_end is None else vs_end, exponent
    )


def differing(found: dict[str, Side]) -> tuple[str, ...]:
    """The parameters whose two directions' intervals do not overlap and which differ by
    MIN_DIFFERENCE or more."""
    if len(found) < 2:
        return ()
    pos, neg = found["positive"], found["negative"]
    return tuple(
        n
        for n in COMPARED
        if disjoint(pos.interval[n], neg.interval[n])
        and abs(getattr(pos, n) - getattr(neg, n)) >= MIN_DIFFERENCE * abs(getattr(pos, n))
    )


def per_direction(
    levels: list[fit.Level], damping_per_gain: float, exponent: float
) -> dict[str, fit.StaticFit]:
    """The whole static curve (δ held at `exponent`) fitted to each direction's levels
    alone: the staircase path's sides, and the report's."""
    out = {}
    for name, (_, sign) in DIRECTIONS.items():
        with contextlib.suppress(ValueError):
            out[name] = fit.fit_static(mirrored(levels, sign), damping_per_gain, exponent=exponent)
    return out
