"""Which fit of the static curve `rtctl identify` writes: a pure function of what the
experiments gave, beside the fits it chooses between (rtctl.offline.identify_fit).

The staircase fits all four parameters where it holds the slow levels that pin Fs and vs
down. A coarse encoder stick-slips there: then Fs, vs and the contact's stiffness come from
the breakaway ramps, simulated (rtctl.offline.identify_breakaway), and the staircase
gives Fc and σ2 with Fs held.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from rtctl.offline.identify_fit import Level, StaticFit

MIN_COUNT_RATE = 25.0  # counts/s: a slower level is not held smoothly on counts alone
FS_HALF_WIDTH = 0.03  # the staircase's Fs is taken when its 95 % half-width is within this share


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
