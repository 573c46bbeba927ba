"""How far the observer's tracking turns on each identified value: the rig as identified
(identify_bootstrap.identified_rig) runs the config's own run with the observer built from
the written model, then again with one value at either end of its 95 % interval; a value
whose interval lets the observer track over TRACKING_TARGET times worse than the written
model's is named uncertain for the observer, with the worst ratio.

Why: the precision a value is held to (identify_precision) is the same on every rig, but how
much an observer's error turns on it is not. On seed 2061's case 10 at 4 096 counts (LuGre,
vs 0.0044) Fc, Fs, vs and σ2 were all within 1.2 % and inside their precision, and the
observer tracked 3.79x worse than the exact one; the truth's vs alone brought it to 0.94x.
Only δ was named uncertain, so the report did not say which value to measure again. The rig
as identified is the one model of the rig identify has: what it shows is the sensitivity of
the tracking to each value there, not the truth's error.

The runs are the config's (its reference, controller, estimator and duration capped at
DURATION_S), on identify.observer_seeds reference seeds where the reference is drawn, in
memory.
"""

from __future__ import annotations

import copy
import math
import statistics
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from rtctl.app.identify_bootstrap import identified_rig
from rtctl.app.identify_plan import derive
from rtctl.app.run import execute
from rtctl.config import RunConfig
from rtctl.offline.identify_fit import PLAUSIBLE_SHAPES, SHAPE

TRACKING_TARGET = {"lugre": 1.5, "gms": 2.0}  # an observer's mse over the exact one's, at most
DURATION_S = 20.0  # the validation's closed-loop runs' (tools/validate_identify.py)
# The ends a value is tried at are kept where the model is still one (observer.model's
# schema): an end beyond is tried at the limit, or not at all where nothing is left.
POSITIVE = ("fs", "fs_negative", "vs", "sigma0", "gms.stiffness", "gms.attraction")
NON_NEGATIVE = ("fc", "fc_negative", "sigma1", "sigma2", "gms.damping")
SHAPES = {SHAPE: PLAUSIBLE_SHAPES}  # what identify tries δ at (identify_fit.shape_ends)


@dataclass(frozen=True)
class Sensitivity:
    """Each value tried: the worst ratio of the observer's mse with it at an end of its
    interval over the written model's, and that end."""

    ratio: dict[str, float]
    at: dict[str, float]

    def beyond(self, model: str) -> dict[str, float]:
        """The values whose interval lets the observer track over its target worse."""
        bound = TRACKING_TARGET[model]
        return {n: r for n, r in self.ratio.items() if r > bound}


def model_value(model: Mapping[str, Any], name: str) -> Any:
    """A model's value by its dotted name (gms.stiffness: model["gms"]["stiffness"]), or None."""
    head, _, tail = name.partition(".")
    return model.get(head, {}).get(tail) if tail else model.get(name)


def set_value(model: dict[str, Any], name: str, value: Any) -> None:
    """Set a model's value by its dotted name, a nested section copied, not shared."""
    head, _, tail = name.partition(".")
    if tail:
        model[head] = {**model.get(head, {}), tail: value}
    else:
        model[name] = value


def observer_sets(model: Mapping[str, Any], kind: str) -> dict[str, Any]:
    """An observer of `kind` built from `model`, as dotted settings."""
    sets: dict[str, Any] = {"observer.kind": kind}
    for key, value in model.items():
        if key == "kind" or value is None:
            continue
        if isinstance(value, dict):
            sets |= {f"observer.model.{key}.{k}": v for k, v in value.items() if v is not None}
        else:
            sets[f"observer.model.{key}"] = value
    return sets


def kept_valid(model: Mapping[str, Any], name: str, end: float) -> float | None:
    """`end` inside what keeps the model one, or None where nothing is left to try (a
    positive value's end at or below zero): POSITIVE, NON_NEGATIVE and SHAPES; Coulomb
    friction at most the static on each side, a side without values of its own being the
    positive one's (FrictionParams.validate)."""
    if not math.isfinite(end) or (name in POSITIVE and end <= 0.0):
        return None
    if name in NON_NEGATIVE:
        end = max(end, 0.0)
    if name in SHAPES:
        lo, hi = SHAPES[name]
        end = min(max(end, lo), hi)
    fc, fs = float(model["fc"]), float(model["fs"])
    fc_negative, fs_negative = model.get("fc_negative"), model.get("fs_negative")
    if name == "fc":
        end = min(end, fs, fs_negative if fc_negative is None and fs_negative else math.inf)
    elif name == "fs":
        end = max(end, fc, fc_negative if fs_negative is None and fc_negative else 0.0)
    elif name == "fc_negative":
        end = min(end, fs_negative or fs)
    elif name == "fs_negative":
        end = max(end, fc_negative or fc)
    return end


def mean_mse(rig: RunConfig, kind: str, model: Mapping[str, Any], seeds: int) -> float:
    """The run's true-velocity mse with the observer built from `model`, averaged over
    `seeds` reference seeds (one where the reference is not drawn)."""
    seeds = seeds if rig.reference.kind == "filtered-noise" else 1
    duration = min(rig.duration_s, DURATION_S)
    out = []
    for i in range(seeds):
        sets = {"duration_s": duration, "reference.seed": rig.reference.seed + i}
        config = derive(rig, sets | observer_sets(model, kind))
        out.append(execute(config, None, record=False).stats.true_mse)
    return statistics.fmean(out)


def sensitivity(
    config: RunConfig,
    kind: str,
    written: dict[str, Any],
    intervals: Mapping[str, tuple[float, float]],
    seeds: int,
) -> Sensitivity:
    """Each value of `intervals` that `written` holds, tried at both ends of its interval
    on the rig as identified over `seeds` reference seeds: the worst ratio of mse to the
    written model's, and where."""
    rig = identified_rig(config, kind, written)
    base = mean_mse(rig, kind, written, seeds)
    ratio: dict[str, float] = {}
    at: dict[str, float] = {}
    for name, (lo, hi) in intervals.items():
        value = model_value(written, name)
        if value is None:
            continue
        for end in (lo, hi):
            tried = kept_valid(written, name, end)
            if tried is None or tried == value:
                continue
            model = copy.deepcopy(written)
            set_value(model, name, tried)
            r = mean_mse(rig, kind, model, seeds) / base if base > 0.0 else math.inf
            if r > ratio.get(name, -math.inf):
                ratio[name], at[name] = r, tried
    return Sensitivity(ratio, at)
