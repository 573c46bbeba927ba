"""A GMS contact's attraction from the sliding sine (rtctl.offline.identify_slide): the
experiment run on the rig, then on the rig as identified (identify_bootstrap.identified_rig)
at each candidate attraction and vs, and the value written where it is sharper than what
the ramps gave."""

from __future__ import annotations

import copy
import dataclasses
import math
from pathlib import Path
from typing import Any, TypeGuard

import numpy as np

from rtctl.app.identify_bootstrap import identified_rig
from rtctl.app.identify_plan import Experiment
from rtctl.app.run import execute
from rtctl.offline.identify_slide import (
    VS_RANGE,
    Simulate,
    SlideFit,
    fit_slide,
    fold,
    folded_command,
)
from rtctl.telemetry.cycle_columns import CycleColumns


def simulator(experiment: Experiment, written: dict[str, Any]) -> Simulate:
    """The folded command of `experiment` on the rig as identified (`written`), with vs and
    the elements' attraction as given; run in memory (rtctl.telemetry.cycle_columns), as
    many times as the fit asks."""
    frequency = experiment.config.reference.frequency_hz
    lead = 1.0 / frequency

    def simulate(vs: float, attraction: float) -> np.ndarray:
        model = copy.deepcopy(written)
        model["vs"] = vs
        model["gms"] = {**model["gms"], "attraction": attraction}
        rig = identified_rig(experiment.config, "gms", model)
        columns = CycleColumns(("t", "u"), rig.cycles)
        result = execute(rig, None, record=False, cycles=columns)
        if result.stats.safe_stop or result.interrupted:
            return np.full(1, math.nan)
        c = columns.columns()
        return fold(c["t"], c["u"], frequency, lead)

    return simulate


def fit_sliding(
    experiment: Experiment,
    recording: Path,
    written: dict[str, Any],
    vs_interval: tuple[float, float],
) -> SlideFit:
    """The attraction and vs the rig's sliding sine (`recording`) chose, by simulating the
    rig as identified under the same experiment."""
    frequency = experiment.config.reference.frequency_hz
    measured = folded_command(recording, frequency, 1.0 / frequency)
    simulate = simulator(experiment, written)
    found = fit_slide(measured, simulate, vs_interval, written["gms"]["attraction"])
    return unresolved_below(found, slowest(experiment))


# A vs whose Stribeck curve has fallen this far below the sine's slowest speed is not seen:
# exp(-2^2) leaves 2 % of Fs - Fc there. Seed 2062's two contacts of vs 0.004-0.005 whose
# written vs (0.05-0.12, from the ramps) put the sine at its fastest centre, sweeping
# 0.02-0.06 rad/s, fitted vs 1.6-2 times the truth inside intervals that left it out.
RESOLVED_SPAN = 2.0


def slowest(experiment: Experiment) -> float:
    """The sliding sine's slowest speed: its centre less its amplitude."""
    reference = experiment.config.reference
    return reference.value - reference.amplitude


def resolved(fit: SlideFit, slowest: float) -> bool:
    """Whether the sine's slowest speed lies within RESOLVED_SPAN of the vs it fitted."""
    return fit.vs * RESOLVED_SPAN >= slowest


def unresolved_below(fit: SlideFit, slowest: float) -> SlideFit:
    """The fit with its vs interval reaching down to the range searched (VS_RANGE) where
    its vs lies below what the sine's slowest speed resolves (`resolved`): the command
    cannot tell that vs from any smaller."""
    if resolved(fit, slowest):
        return fit
    lo, hi = fit.interval["vs"]
    interval = {**fit.interval, "vs": (min(VS_RANGE[0], lo), hi)}
    return dataclasses.replace(fit, interval=interval)


def bounded(interval: tuple[float, float] | None) -> TypeGuard[tuple[float, float]]:
    """Whether a vs interval has two finite, positive ends (a ratio to compare, a grid to
    span)."""
    return interval is not None and all(math.isfinite(x) and x > 0.0 for x in interval)


def apart(fit: SlideFit, interval: tuple[float, float] | None) -> bool:
    """Whether the slide's vs interval and `interval` (bounded) do not overlap: the sine and
    the experiment the written vs came from contradict each other."""
    if not bounded(interval):
        return False
    lo, hi = fit.interval["vs"]
    return hi < interval[0] or lo > interval[1]


def sharper(fit: SlideFit, interval: tuple[float, float] | None) -> bool:
    """Whether the slide's vs interval is narrower (by ratio) than `interval`, and its vs
    was not at the edge of what it searched."""
    if "vs" in fit.on_edge:
        return False
    if not bounded(interval):
        return True
    lo, hi = fit.interval["vs"]
    return hi / lo < interval[1] / interval[0]
