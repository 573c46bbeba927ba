"""The experiments of `rtctl identify`, planned from the config and checked against the safety
section before anything moves (a level beyond safety.max_velocity, a staircase that leaves
safety.position_window, a plan longer than identify.max_total_s):

1. staircase: the PI (identify.kp, identify.ki) holds log-spaced velocity levels from
   identify.v_min to identify.v_max, alternating direction so the travel stays near the
   start; each level's dwell is settle_s plus the longer of min_dwell_s (fast_dwell_s for
   the fastest, which pin σ2) and the time counts_per_level counts take at that speed (a
   coarse encoder waits longer at low speed), at most max_dwell_s;
2. breakaway: a command ramp from rest each way (rtctl.core.excitations:CommandRamp), and
   a faster one each way (identify.fast_ramp_rate) fitted jointly with it;
3. presliding: a command sine below Fc (rtctl.core.excitations:CommandSine), planned once Fc
   is known;
4. GMS: a sliding sine, the PI holding a velocity sine about vs that never reverses
   (rtctl.offline.identify_slide), planned once vs is known, where the encoder resolves it.

Each is an ordinary run's config: the observer off, no CAN frames or live view.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from rtctl.config import RunConfig
from rtctl.config.loading import build_config
from rtctl.config.schema import set_dotted, to_plain
from rtctl.config.settings import IdentifyConfig
from rtctl.errors import ConfigError
from rtctl.offline.identify_fit import FAST_LEVELS

# What every experiment sets: the observer off (it is what is being identified), no CAN
# frames or live view, the MCAP where the experiment puts it.
EXPERIMENT: dict[str, Any] = {
    "observer.kind": "none",
    "log.can_frames": False,
    "log.rerun": "off",
    "log.out": None,
}


# A ramp's run ends this long after its stop, the load at rest again (it coasts to rest from
# ramp_stop_velocity in a fraction of this); its planned duration, to 3× the config's Fs, is
# the bound the limits are checked against.
RAMP_COAST_S = 2.0
# A faster ramp's name: its direction's, with this (fitted jointly with that direction's)
FAST = " fast"


@dataclass(frozen=True)
class Experiment:
    name: str
    config: RunConfig
    seconds: float


def derive(base: RunConfig, sets: dict[str, Any]) -> RunConfig:
    plain = to_plain(base)
    plain["schedule"] = []
    for key, value in sets.items():
        set_dotted(plain, key, value)
    return build_config(plain)


def staircase_plan(config: RunConfig) -> tuple[tuple[float, ...], tuple[float, ...]]:
    ident = config.identify
    q = 2.0 * math.pi / config.encoder.counts_per_rev
    n = ident.levels
    ratio = (ident.v_max / ident.v_min) ** (1.0 / (n - 1))
    speeds = [ident.v_min * ratio**i for i in range(n)]
    levels: list[float] = []
    dwell: list[float] = []
    for i, v in enumerate(speeds):
        counting = min(ident.max_dwell_s, ident.counts_per_level * q / v)
        least = ident.min_dwell_s
        if i >= n - FAST_LEVELS:  # the levels σ2's line is drawn through
            least = max(least, ident.fast_dwell_s)
        hold = ident.settle_s + max(least, counting)
        for sign in (1.0, -1.0):
            levels.append(sign * v)
            dwell.append(hold)
    return tuple(levels), tuple(dwell)


def plan(config: RunConfig) -> list[Experiment]:
    """The experiments, checked against the limits; a ConfigError before anything moves.
    The ramps' faster twins (identify.fast_ramp_rate) where that is set."""
    ident = config.identify
    safety = config.safety
    if ident.v_min >= ident.v_max:
        raise ConfigError("identify.v_min", f"below identify.v_max = {ident.v_max:g}", ident.v_min)
    if ident.v_max >= safety.max_velocity:
        raise ConfigError(
            "identify.v_max",
            f"a staircase inside safety.max_velocity (< {safety.max_velocity:g} rad/s)",
            ident.v_max,
        )
    if ident.ramp_stop_velocity >= safety.max_velocity:
        raise ConfigError(
            "identify.ramp_stop_velocity",
            f"below safety.max_velocity = {safety.max_velocity:g} rad/s",
            ident.ramp_stop_velocity,
        )
    levels, dwell = staircase_plan(config)
    if safety.position_window is not None:
        lo, hi = safety.position_window
        reach = max(abs(v) * d for v, d in zip(levels, dwell, strict=True))
        if reach >= min(-lo, hi):
            raise ConfigError(
                "identify.v_max",
                f"a staircase whose longest level ({reach:.3g} rad) stays inside "
                f"safety.position_window",
                ident.v_max,
            )
        reach = slide_reach(config)
        if reach >= min(-lo, hi):
            raise ConfigError(
                "identify.slide_periods",
                f"a sliding sine whose travel (up to {reach:.3g} rad) stays inside "
                "safety.position_window",
                ident.slide_periods,
            )
    stair_s = sum(dwell)
    stair = derive(
        config,
        {
            **EXPERIMENT,
            "duration_s": stair_s,
            "reference.kind": "levels",
            "reference.levels": list(levels),
            "reference.dwell_s": list(dwell),
            "controller.kind": "pi",
            "controller.kp": ident.kp,
            "controller.ki": ident.ki,
            "controller.params": {},
        },
    )
    if 0.0 < ident.fast_ramp_rate <= ident.ramp_rate:
        raise ConfigError(
            "identify.fast_ramp_rate",
            f"0 (none) or above identify.ramp_rate = {ident.ramp_rate:g}",
            ident.fast_ramp_rate,
        )
    experiments = [Experiment("staircase", stair, stair_s)]
    rates = [("", ident.ramp_rate)]
    if ident.fast_ramp_rate > 0.0:
        rates.append((FAST, ident.fast_ramp_rate))
    for suffix, rate in rates:
        for name, direction in (("breakaway+", 1.0), ("breakaway-", -1.0)):
            experiments.append(_ramp(config, name + suffix, direction, rate))
    total = sum(e.seconds for e in experiments) + later_seconds(config)
    if total > ident.max_total_s:
        raise ConfigError(
            "identify.max_total_s",
            f"at least the plan's {total:.0f} s (or fewer levels, a higher v_min, "
            "fewer counts_per_level)",
            ident.max_total_s,
        )
    return experiments


def _ramp(config: RunConfig, name: str, direction: float, rate: float) -> Experiment:
    ident = config.identify
    ramp_s = 2.0 + config.observer.model.fs * 3.0 / rate  # to 3x the config's Fs
    sets = {
        **EXPERIMENT,
        "duration_s": ramp_s,
        "reference.kind": "constant",
        "reference.value": 0.0,
        "controller.kind": "rtctl.core.excitations:CommandRamp",
        "controller.params": {
            "rate": rate,
            "direction": direction,
            "stop_velocity": ident.ramp_stop_velocity,
            "hold_s": 0.5,
            "coast_s": RAMP_COAST_S,
        },
    }
    return Experiment(name, derive(config, sets), ramp_s)


def companion(ramp: str) -> str:
    """The name of a breakaway ramp's faster twin (identify.fast_ramp_rate)."""
    return ramp + FAST


def presliding_experiment(config: RunConfig, fc: float) -> Experiment:
    ident = config.identify
    return Experiment(
        "presliding",
        derive(
            config,
            {
                **EXPERIMENT,
                "duration_s": ident.sine_duration_s,
                "reference.kind": "constant",
                "reference.value": 0.0,
                "controller.kind": "rtctl.core.excitations:CommandSine",
                "controller.params": {
                    "amplitude": ident.sine_share * fc,
                    "frequency_hz": ident.sine_frequency_hz,
                },
            },
        ),
        ident.sine_duration_s,
    )


# The sliding sine's centre: the written vs, inside the plausible 0.004-0.04 (where the
# written vs is wide, the sine still runs down the Stribeck curve of any plausible contact)
SLIDE_SPEEDS = (0.004, 0.04)
SLIDE_SWING = 0.5  # its amplitude, a share of the centre: v from 0.5 to 1.5 times it


def slide_seconds(ident: IdentifyConfig) -> float:
    """The sliding sine's duration: one period to settle, then slide_periods."""
    return (1 + ident.slide_periods) / ident.slide_frequency_hz


def slide_reach(config: RunConfig) -> float:
    """The farthest a sliding sine may travel from its start (at the fastest centre)."""
    return SLIDE_SPEEDS[1] * (1.0 + SLIDE_SWING) * slide_seconds(config.identify)


# A sliding sine that ran far above the vs it fitted is run again about that vs, up to
# this many sines in all (identify._slide)
SLIDES = 3


def later_seconds(config: RunConfig) -> float:
    """The rig time of the experiments planned once the first are fitted (presliding, and
    the sliding sines where they run), at most."""
    return config.identify.sine_duration_s + SLIDES * slide_seconds(config.identify)


def slide_experiment(config: RunConfig, vs: float) -> Experiment | None:
    """The sliding sine about `vs` (inside SLIDE_SPEEDS); None where a period at its centre
    moves fewer than identify.slide_counts counts (the folded command would be the
    encoder's)."""
    ident = config.identify
    centre = min(max(vs, SLIDE_SPEEDS[0]), SLIDE_SPEEDS[1])
    q = 2.0 * math.pi / config.encoder.counts_per_rev
    if centre / ident.slide_frequency_hz < ident.slide_counts * q:
        return None
    seconds = slide_seconds(ident)
    sets = {
        **EXPERIMENT,
        "duration_s": seconds,
        "reference.kind": "sine",
        "reference.value": centre,
        "reference.amplitude": SLIDE_SWING * centre,
        "reference.frequency_hz": ident.slide_frequency_hz,
        "controller.kind": "pi",
        "controller.kp": ident.kp,
        "controller.ki": ident.ki,
        "controller.params": {},
    }
    return Experiment("sliding", derive(config, sets), seconds)
