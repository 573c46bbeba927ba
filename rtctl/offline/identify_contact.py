"""The contact from recorded experiments: where it first moved and how stiff it is before.

- Breakaway (command ramps from rest): the command when the encoder has moved
  `breakaway_counts` from rest, each direction: a check on Fs from the curve.
- Presliding (a command sine below Fc): the position's amplitude at the sine's frequency by
  least squares on the counts; the presliding stiffness is A/X + J·ω² (the inertia's share
  taken out). LuGre's σ0 is that stiffness; GMS's N equal elements share it (k = K/N). When the
  motion stays within a few counts the stiffness is not determined: the interval's upper end
  is infinite and a documented choice is written (see `choose_stiffness`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rtctl.offline.identify_fit import read_columns


def moving_travel(rad_per_count: float, counts: int, travel: float) -> float:
    """The travel from rest that counts as moving: `travel`, and at least `counts` counts."""
    return max(travel, counts * rad_per_count)


def ramp_motion(
    path: Path, rad_per_count: float, counts: int, travel: float
) -> tuple[float, float]:
    """A breakaway ramp's two commands: at the cycle the load had moved `travel` (and at
    least `counts` counts) from where it started, past presliding, which gives way gradually,
    into sliding; and its largest |command|, where the load slid past the ramp's stop
    velocity (the ramp stops there), beyond presliding whatever the contact's stiffness.
    Both nan where the load never moved that far."""
    c, _ = read_columns(path)
    moved = np.abs(c["position"] - c["position"][0])
    beyond = np.flatnonzero(moved >= moving_travel(rad_per_count, counts, travel))
    if beyond.size == 0:
        return math.nan, math.nan
    return float(c["u"][beyond[0]]), float(np.max(np.abs(c["u"])))


@dataclass(frozen=True)
class Presliding:
    amplitude: float  # of the command
    displacement: float  # of the position at the sine's frequency, rad
    counts_peak_to_peak: int
    stiffness: float  # A/X + J·ω²
    interval: tuple[float, float]
    determined: bool


def presliding(
    path: Path, frequency_hz: float, amplitude: float, inertia: float, rad_per_count: float
) -> Presliding:
    c, _ = read_columns(path)
    t, x = c["t"], c["position"]
    keep = t >= 1.0 / frequency_hz  # past the first period
    t, x = t[keep], x[keep] - np.mean(x[keep])
    w = 2.0 * math.pi * frequency_hz
    basis = np.column_stack([np.sin(w * t), np.cos(w * t), np.ones_like(t)])
    coef, *_ = np.linalg.lstsq(basis, x, rcond=None)
    displacement = float(math.hypot(coef[0], coef[1]))
    counts = np.round(x / rad_per_count)
    pp = int(counts.max() - counts.min()) if counts.size else 0
    inertial = inertia * w * w
    # the amplitude is known to half a count (quantisation); with no count changed, only
    # that it is under half of one
    lo_x = max(0.0, displacement - rad_per_count / 2.0) if pp else 0.0
    hi_x = displacement + rad_per_count / 2.0 if pp else rad_per_count / 2.0
    stiffness = amplitude / displacement + inertial if displacement > 0 else math.inf
    upper = amplitude / lo_x + inertial if lo_x > 0 else math.inf
    lower = amplitude / hi_x + inertial
    determined = pp >= 3 and math.isfinite(upper)
    return Presliding(amplitude, displacement, pp, stiffness, (lower, upper), determined)


def choose_stiffness(p: Presliding) -> tuple[float, str]:
    """The presliding stiffness to write. Measured when the motion spans three counts or
    more; from one or two counts, the same estimate, said to be poor; with no count at all,
    the interval has no upper end and the softest stiffness the data allow (its lower end:
    the motion just under one count) is written. A stiffer bristle than the encoder resolves
    cannot be seen by a loop that only sees counts; the softest consistent one keeps the
    observer's presliding force within what the counts confirm (in our sweeps at 4 096
    counts it tracks as well as the true one or better)."""
    if p.determined:
        return p.stiffness, "measured from the presliding sine"
    if p.counts_peak_to_peak > 0 and math.isfinite(p.stiffness):
        return p.stiffness, (
            f"poorly determined: the presliding motion spans {p.counts_peak_to_peak} count(s); "
            "written: the estimate from the sine"
        )
    return p.interval[0], (
        "not determined: the presliding motion stays inside one count; written: the softest "
        "stiffness the data allow (the interval's lower end)"
    )


def lugre_damping(sigma0: float, inertia: float, zeta: float = 0.25) -> float:
    """σ1 at the bristles' damping ratio ζ = σ1 / (2·√(σ0·J)): the breakaway fit's ratio
    (identify_breakaway), or lightly damped ones (0.25) where no ramp was fitted. Around
    the paper's contact the observer is insensitive to it (σ1 5–20 at the paper's σ0 in
    our sweep); on bristles of 0.93 a ratio of 0.25 tracked 3.7× worse."""
    return 2.0 * zeta * math.sqrt(sigma0 * inertia)


def lugre_passive(sigma1: float, sigma2: float, fs: float, fc: float) -> bool:
    """The passivity condition usually quoted for LuGre's map v → F, σ1 < 4·σ2·Fc/(Fs − Fc):
    reported beside the written σ1, not acted on (the observer in this project injects the
    velocity error, and its own dissipativity does not rest on it)."""
    if fs <= fc:
        return True
    return sigma1 < 4.0 * sigma2 * fc / (fs - fc)
