"""The staircase fit's own bias, measured where the rig was identified: a parametric bootstrap.

A staircase level is a closed loop's mean, and near vs the loop's ripple (the encoder's
counts, the estimator's lag) biases the mean friction by a share of Fs that the fit's
Jacobian, which sees only the levels' scatter, knows nothing of: at 65 536 counts a fit 1-2 %
low in Fs had an interval ±0.3 % wide. So the rig as identified is simulated — the simulated
backend with the identified friction as its own, the rig's plant, sensing and protocol — under
the same staircase, and fitted the same way. Where the method is biased, the fit of the
simulated rig misses the values it was given, mostly by about what the identification missed
the rig's by. The interval is widened towards the value less that miss, by
1 + CORRECTION_DOUBT times it; the value is not moved: the miss depends on what the
experiments do not pin down (one drawn rig's negative Fs was missed by 0.2 % or by 7 % as σ0
went from 5 000 to 573), so it tells how far the value may be off, not by how much it is.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from rtctl.app import identify_directions as directions
from rtctl.app.identify_plan import derive, plan
from rtctl.app.run import execute
from rtctl.config import RunConfig
from rtctl.config.schema import to_plain
from rtctl.offline import identify_fit as fit
from rtctl.offline.identify_fit import SHAPE
from rtctl.telemetry.cycle_columns import CycleColumns

# The share beyond the bias the truth may lie: the simulated rig is the identified one, not
# the rig (its bias is measured one step away from the truth's).
CORRECTION_DOUBT = 0.5
FRICTION_KEYS = (
    "fc",
    "fs",
    "vs",
    "sigma2",
    "sigma0",
    "sigma1",
    "stribeck_exponent",
    "fc_negative",
    "fs_negative",
)

Measure = Callable[[list[fit.Level]], dict[str, float]]


def identified_rig(config: RunConfig, model: str, written: dict[str, Any]) -> RunConfig:
    """The rig as identified: simulated (lockstep, the in-process bus), the written friction
    its contact's, with no drift (a drift is not identified); the plant the model the
    controller knows (`plant`: a sim.plant apart from it is a rehearsal's, not known), no
    injected faults; the encoder and the protocol the rig's."""
    sets: dict[str, Any] = {
        "backend": "sim",
        "clock": "lockstep",
        "can.interface": "virtual",
        "sim.plant": None,
        "sim.faults": {},
        "sim.friction.kind": model,
        "sim.friction.drift_share": 0.0,
        "sim.friction.fc_negative": None,
        "sim.friction.fs_negative": None,
    }
    sets |= {f"sim.friction.{k}": written[k] for k in FRICTION_KEYS if k in written}
    if model == "gms":
        sets |= {f"sim.friction.gms.{k}": v for k, v in written["gms"].items()}
    return derive(config, sets)


def simulated_levels(config: RunConfig, model: str, written: dict[str, Any]) -> list[fit.Level]:
    """The staircase's levels on the identified rig (`identified_rig`); none where its run
    stopped. A function of its arguments alone: it runs in a worker process beside the
    ramps' fits."""
    rig = identified_rig(config, model, written)
    stair = plan(rig)[0]
    q = 2.0 * math.pi / rig.encoder.counts_per_rev
    kept = CycleColumns(("t", "u", "position"), stair.config.cycles)
    result = execute(stair.config, None, record=False, cycles=kept)
    if result.stats.safe_stop or result.interrupted:
        return []
    reference = stair.config.reference
    return fit.levels_of(
        kept.columns(), reference.levels, reference.dwell_s, rig.identify.settle_s, q
    )


def bias_of(
    levels: list[fit.Level], measure: Measure, values: dict[str, float]
) -> dict[str, float]:
    """What `measure` (the staircase's levels → the values identify writes) misses `values`
    by on the simulated rig's levels: measured − given, per value; none where they do not
    fit."""
    try:
        measured = measure(levels)
    except ValueError:
        return {}
    return {n: measured[n] - values[n] for n in values if n in measured}


def widened(interval: tuple[float, float], bias: float) -> tuple[float, float]:
    """An interval reaching towards the value less its bias, (1 + CORRECTION_DOUBT)·|bias|
    beyond its own end on that side."""
    if not math.isfinite(bias):
        return interval
    lo, hi = interval
    reach = -(1.0 + CORRECTION_DOUBT) * bias
    return (min(lo, lo + reach), max(hi, hi + reach))


def widen_static(static: fit.StaticFit, bias: dict[str, float]) -> fit.StaticFit:
    """The static fit with the interval of each value that has a bias widened (`widened`)."""
    interval = dict(static.interval)
    for name in (*fit.NAMES, SHAPE):
        if name in bias and name in interval:
            interval[name] = widened(interval[name], bias[name])
    return dataclasses.replace(static, interval=interval)


def staircase_measure(damping_per_gain: float, exponent: float, split: bool) -> Measure:
    """The staircase path's values from its levels, as identify gets them (δ held at
    `exponent`): the pooled curve; or, where the directions were split, each direction's Fc
    and Fs (the negative's as fc_negative, fs_negative) and their combined vs and σ2; and
    the δ a free fit finds."""

    def measure(levels: list[fit.Level]) -> dict[str, float]:
        pooled = fit.fit_static(levels, damping_per_gain, exponent=exponent)
        lo, hi = fit.fit_static(levels, damping_per_gain, shape=True).interval[SHAPE]
        free_shape = {SHAPE: (lo + hi) / 2.0}  # a free δ's, taken or not
        if not split:
            return {n: float(getattr(pooled, n)) for n in fit.NAMES} | free_shape
        whole = directions.per_direction(levels, damping_per_gain, exponent)
        if len(whole) < 2:
            raise ValueError("a direction too thin to fit")
        pos, neg = whole["positive"], whole["negative"]
        both = directions.combined(pooled, whole)
        return free_shape | {
            "fc": pos.fc,
            "fs": pos.fs,
            "fc_negative": neg.fc,
            "fs_negative": neg.fs,
            "vs": both.vs,
            "sigma2": both.sigma2,
        }

    return measure


@dataclass(frozen=True)
class Bootstrap:
    """What the staircase's bootstrap simulates (`rig`, observer.model values) and what its
    fit of the simulated rig is compared with (`given`, by name)."""

    rig: dict[str, Any]
    given: dict[str, float]
    split: bool  # each direction's curve apart


def planned(
    config: RunConfig,
    static: fit.StaticFit,
    whole: dict[str, fit.StaticFit],
    split: bool,
    contact: dict[str, Any],
) -> Bootstrap:
    """The rig as the staircase fitted it: the pooled curve, or where the directions are
    split each direction's Fc and Fs and their combined vs and σ2. The contact the staircase
    does not pin down is `contact`'s (σ0 and σ1, or a GMS's elements, as observer.model
    values), the rest the config's."""
    given = {n: float(getattr(static, n)) for n in fit.NAMES}
    if split and len(whole) == 2:
        pos, neg = whole["positive"], whole["negative"]
        both = directions.combined(static, whole)
        given = {"fc": pos.fc, "fs": pos.fs, "vs": both.vs, "sigma2": both.sigma2}
        given |= {"fc_negative": neg.fc, "fs_negative": neg.fs}
    else:
        split = False
    if SHAPE in static.interval:  # a free δ's miss of the δ the rig is simulated with
        given[SHAPE] = static.exponent
    rig: dict[str, Any] = {**to_plain(config.observer.model), **contact, **given}
    rig |= {SHAPE: static.exponent, "fs": max(given["fs"], given["fc"])}
    if not split:
        rig["fc_negative"] = rig["fs_negative"] = None
    else:
        rig["fs_negative"] = max(given["fs_negative"], given["fc_negative"])
    return Bootstrap(rig, given, split)


def widen_staircase(
    static: fit.StaticFit,
    whole: dict[str, fit.StaticFit],
    boot: Bootstrap,
    levels: list[fit.Level],
    damping_per_gain: float,
) -> tuple[fit.StaticFit, dict[str, fit.StaticFit], dict[str, float]]:
    """The staircase's fits with their intervals widened by its bias at them (the simulated
    rig's `levels` fitted the same way), before they are tested on the ramps: an interval
    that leaves out the bias leaves out the values that predict the ramps. The pooled fit's,
    or where the directions are split each direction's. Also the biases, by name."""
    measure = staircase_measure(damping_per_gain, static.exponent, boot.split)
    bias = bias_of(levels, measure, boot.given)
    if not boot.split:
        return widen_static(static, bias), whole, bias
    sided = {
        "positive": {n: bias[n] for n in fit.NAMES if n in bias},
        "negative": {n: bias[m] for n, m in _NEGATIVE.items() if m in bias},
    }
    pooled = widen_static(static, {n: b for n, b in bias.items() if n == SHAPE})
    return pooled, {name: widen_static(side, sided[name]) for name, side in whole.items()}, bias


# the negative side's values by the names its fit has them
_NEGATIVE = {"fc": "fc_negative", "fs": "fs_negative", "vs": "vs", "sigma2": "sigma2"}
