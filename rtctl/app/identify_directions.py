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

from rtctl.offline import identify_fit as fit
from rtctl.offline.identify_breakaway import BreakawayFit
from rtctl.offline.identify_decide import Decision, resolved

# direction → its breakaway ramp's experiment, and the sign of its velocities
DIRECTIONS = {"positive": ("breakaway+", 1.0), "negative": ("breakaway-", -1.0)}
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
) -> dict[str, float]:
    """Each direction's Fc from its resolved levels with the pooled fit's Fs, vs and δ held
    (the values the breakaway ramps hold while their Fs is fitted); a direction too thin to
    fit is left out."""
    out = {}
    for name, (_, sign) in DIRECTIONS.items():
        own = [lv for lv in mirrored(levels, sign) if resolved(lv, q)]
        with contextlib.suppress(ValueError):
            out[name] = fit.fit_static(
                own, damping_per_gain, pooled.fs, pooled.vs, pooled.exponent
            ).fc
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
) -> dict[str, Side]:
    """Each direction's Fc and Fs, by the path the decision took (δ held at the pooled
    fit's): on the staircase path its whole curve (`whole`, per_direction's)."""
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
                side = whole[name]
                interval = {n: side.interval[n] for n in COMPARED}
                how = {n: f"fitted to the {name} levels" for n in COMPARED}
                out[name] = Side(side.fc, side.fs, interval, how)
        except ValueError:
            continue
    return out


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
