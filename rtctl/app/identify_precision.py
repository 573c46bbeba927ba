"""Which identified values are uncertain: those whose 95 % interval reaches farther from the
written value than the precision identify is held to, or that the experiments did not
determine.

The precision is the one the validation (rtctl.app.identify_validation) scores identify by:
±3 % on Fc, Fs and σ2, ±15 % on vs. A value known no better than that may well be within it,
but nothing in the data says so, and an observer built from it can track worse than one with
the exact model. The report names each such value and why, so that a user who sees the
observer track poorly knows which parameter to measure again (a finer encoder, a slower ramp,
more levels). An interval is judged by how far it reaches on its farther side, not by its
half-width: a bias-widened or hulled interval is lopsided, and one of ±2.1 % half-width
reaching 4 % above a 4 096-count Fs written 3.5 % low named nothing (seed 2043).

A value whose interval reaches beyond twice its precision, or whose note says the experiments
contradict each other, is not determined at all: its interval is all the report vouches for
(a 1 024-count staircase that resolves no level near vs leaves vs anywhere in a factor of
several). The report says so of each such value (`not_determined`), and the validation, at the
coarsest encoder, counts a value said so as flagged rather than wrong (the issue's terms).
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from rtctl.offline.identify_fit import SHAPE, half_width

PRECISION = {"fc": 0.03, "fs": 0.03, "vs": 0.15, "sigma2": 0.03}
# the negative direction's, where it was written apart, as the positive's
PRECISION |= {"fc_negative": 0.03, "fs_negative": 0.03}
# The Stribeck curve's δ, which a coarse encoder's staircase leaves at the paper's 2: an
# observer with 2 on a contact of 2.6 tracked 2.1x worse than the exact one (a validation
# truth at 4 096 counts, seed 2038) with every other value within its precision.
PRECISION |= {SHAPE: 0.15}
# LuGre's σ1, where the breakaway edges chose the bristles' damping ratio: known to a
# factor of 2 either way (identify_breakaway.RATIO_MODEL_FACTOR: ±75 %, and σ0's interval
# on top), the observer is insensitive to it (σ1 5-20 tracked alike at the paper's σ0:
# identify_contact.lugre_damping); with the ratio at 0.25 on bristles of 0.93 (a factor of
# 3.7) it tracked 3.7x worse. An interval wider than ±100 % is named: the edges allowing
# every ratio from 0.1 to 1 is.
PRECISION |= {"sigma1": 1.0}
# A GMS contact's attraction, where its ramps' edges chose it (identify_gms_ramp): one ramp
# shows it to a factor of about 1.4 (MODEL_LOG_ATTRACTION); an interval wider than ±50 % is
# named.
PRECISION |= {"gms.attraction": 0.5}
NOT_DETERMINED = "NOT DETERMINED"
# Beyond this many times its precision a value is not determined (twice: the tolerance the
# validation allows at 1 024 counts, so that no value it counts as flagged was within it).
UNDETERMINED_FACTOR = 2.0
# A value the experiments do not reach (a GMS contact's attraction and damping), written as
# the config has it: uncertain by construction, whatever the rig's is.
NOT_IDENTIFIED = "kept from the config: not identified by these experiments"


def reach(value: float, interval: tuple[float, float]) -> tuple[float, float]:
    """How far an interval reaches below and above a value, each relative to it (inf where
    the interval is not finite or the value is zero)."""
    lo, hi = interval
    if not (math.isfinite(lo) and math.isfinite(hi)) or value == 0.0:
        return math.inf, math.inf
    return max(0.0, (value - lo) / abs(value)), max(0.0, (hi - value) / abs(value))


# Values whose intervals are a factor either way (δ's model floor, σ1's from the damping
# ratio's): lopsided by construction, so they are held to their precision on half-width, as
# they are scored.
BY_FACTOR = (SHAPE, "sigma1", "gms.attraction")


def _judged(name: str, value: float, interval: tuple[float, float]) -> tuple[float, str]:
    """How far the interval reaches from the value as `name` is held to it (its farther
    side; BY_FACTOR's half-width), relative, and as the report shows it."""
    if name in BY_FACTOR:
        below = above = half_width(value, interval)
    else:
        below, above = reach(value, interval)
    if math.isinf(below) or math.isinf(above):
        shown = "unbounded"
    elif round(100 * below) == round(100 * above):
        shown = f"±{100 * above:.0f} %"
    else:
        shown = f"−{100 * below:.0f} %/+{100 * above:.0f} %"
    return max(below, above), shown


def beyond(name: str, value: float, interval: tuple[float, float]) -> bool:
    """The interval reaches farther from the value than `name`'s precision on either side
    (BY_FACTOR's: its half-width is wider than that)."""
    return _judged(name, value, interval)[0] > PRECISION[name]


def uncertain(
    values: Mapping[str, float],
    intervals: Mapping[str, tuple[float, float]],
    notes: Mapping[str, str],
) -> dict[str, str]:
    """Name → why, for each value of PRECISION's given whose note says it was not determined
    or whose interval reaches beyond its precision (`beyond`), and each value whose note
    says it was not identified."""
    out = {
        name: "not identified: the config's value, written as it is"
        for name, note in notes.items()
        if NOT_IDENTIFIED in note
    }
    undetermined = not_determined(values, intervals, notes)
    for name, precision in PRECISION.items():
        if name not in values:
            continue
        share, shown = _judged(name, values[name], intervals.get(name, (math.nan, math.nan)))
        if NOT_DETERMINED in notes.get(name, ""):
            out[name] = f"written not determined (its note says why); 95 % interval {shown}"
        elif name in undetermined:
            out[name] = (
                f"not determined: 95 % interval {shown} of it, beyond twice the "
                f"±{100 * precision:.0f} % held to"
            )
        elif share > precision:
            out[name] = f"95 % interval {shown} of it, beyond the ±{100 * precision:.0f} % held to"
    return out


def not_determined(
    values: Mapping[str, float],
    intervals: Mapping[str, tuple[float, float]],
    notes: Mapping[str, str],
) -> tuple[str, ...]:
    """The values of PRECISION's given that the experiments did not determine: written not
    determined (their note says so) or with an interval reaching beyond UNDETERMINED_FACTOR
    times their precision."""
    return tuple(
        name
        for name, precision in PRECISION.items()
        if name in values
        and (
            NOT_DETERMINED in notes.get(name, "")
            or _judged(name, values[name], intervals.get(name, (math.nan, math.nan)))[0]
            > UNDETERMINED_FACTOR * precision
        )
    )
