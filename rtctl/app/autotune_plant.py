"""The plant `rtctl autotune` tunes on: the rig as configured, its friction the identified
model, simulated in lockstep; and the friction draws `--robust` scores each trial over.

The identified model is the config's `observer.model` (the fragment `rtctl identify` wrote,
layered on the rig's config); its 95 % intervals are that fragment's comments, which
`rtctl identify` writes in one fixed form (`#   fs: [lo, hi] (how it was got)`).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rtctl.config import RunConfig
from rtctl.errors import ConfigError

STATIC = ("fc", "fs", "vs", "sigma2")
DRAWN = (*STATIC, "sigma0")
_INTERVAL = re.compile(r"^#\s+(fc|fs|vs|sigma2): \[([^,\]]+), ([^\]]+)\]")
_SIGMA0 = re.compile(r"^#\s+sigma0: .*95 % \[([^,\]]+), ([^\]]+)\]")
_HEADER = re.compile(r"^# rtctl identify .*")


def tuning_values(config: RunConfig, duration_s: float) -> dict[str, Any]:
    """The config keys that make the configured rig the simulated plant of the search: the
    identified friction as the true friction, lockstep, no recording."""
    model = config.observer.model
    values: dict[str, Any] = {
        "backend": "sim",
        "clock": "lockstep",
        "duration_s": duration_s,
        "log.out": None,
        "log.can_frames": False,
        "log.rerun": "off",
        "schedule": [],
    }
    if config.observer.kind != "none":
        values["sim.friction.kind"] = config.observer.kind
    for name in ("fs", "fc", "vs", "sigma0", "sigma1", "sigma2"):
        values[f"sim.friction.{name}"] = float(getattr(model, name))
    gms = model.gms
    values["sim.friction.gms"] = {
        "elements": gms.elements,
        "stiffness": gms.stiffness,
        "damping": gms.damping,
        "attraction": gms.attraction,
        "fractions": None if gms.fractions is None else list(gms.fractions),
    }
    return values


@dataclass(frozen=True)
class Identification:
    source: str  # the file and its header line, or what stood in for it
    intervals: dict[str, tuple[float, float]]  # finite ones only


def read_identification(paths: list[Path]) -> Identification:
    """The last identify fragment among the config files: its header and intervals."""
    found = Identification("none among the config files (the observer.model as configured)", {})
    for path in paths:
        try:
            lines = path.read_text(encoding="utf-8").splitlines()
        except OSError:
            continue  # the config loader has already said what it could not read
        header = next((ln for ln in lines if _HEADER.match(ln)), None)
        if header is None:
            continue
        intervals: dict[str, tuple[float, float]] = {}
        for line in lines:
            m = _INTERVAL.match(line) or _SIGMA0.match(line)
            if m is None:
                continue
            name = m.group(1) if m.re is _INTERVAL else "sigma0"
            lo, hi = (float(x) for x in m.groups()[-2:])
            if math.isfinite(lo) and math.isfinite(hi) and 0 < lo <= hi:
                intervals[name] = (lo, hi)
        found = Identification(f"{path} ({header[2:]})", intervals)
    return found


def robust_mode(text: str) -> str | float:
    """`none`, `intervals` or a percentage (`20`: each friction value ±20 %)."""
    if text in ("none", "intervals"):
        return text
    try:
        pct = float(text)
    except ValueError:
        raise ConfigError("autotune.robust", "none, intervals or a percentage", text) from None
    if not 0.0 < pct < 100.0:
        raise ConfigError("autotune.robust", "a percentage in (0, 100)", text)
    return pct


def friction_draws(
    config: RunConfig, mode: str | float, ident: Identification, count: int, seed: int
) -> tuple[list[dict[str, float]], dict[str, tuple[float, float]]]:
    """`count` draws of the true friction (one a run of a trial; the same for every trial,
    so trials are compared on the same plants), and the ranges they were drawn from. Each
    value log-uniform in its range (they span a factor); Fc kept below Fs."""
    if mode == "none":
        return [{} for _ in range(count)], {}
    model = config.observer.model
    ranges: dict[str, tuple[float, float]] = {}
    for name in DRAWN:
        value = float(getattr(model, name))
        if isinstance(mode, float):
            ranges[name] = (value * (1 - mode / 100.0), value * (1 + mode / 100.0))
        elif name in ident.intervals:
            lo, hi = ident.intervals[name]
            ranges[name] = (min(lo, value), max(hi, value))
    if not ranges:
        raise ConfigError(
            "autotune.robust",
            "identify's 95 % intervals in a --config fragment (or a percentage)",
            ident.source,
        )
    rng = np.random.default_rng(seed)
    draws = []
    for _ in range(count):
        draw = {
            name: float(math.exp(rng.uniform(math.log(lo), math.log(hi))))
            for name, (lo, hi) in ranges.items()
        }
        fs = draw.get("fs", float(model.fs))
        if draw.get("fc", float(model.fc)) > 0.98 * fs:
            draw["fc"] = 0.98 * fs
        draws.append({f"sim.friction.{k}": v for k, v in draw.items()})
    return draws, ranges
