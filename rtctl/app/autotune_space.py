"""The settings `rtctl autotune` searches: the default space from the config, or a `--space`
file, each range checked through the config schema before any run.

A space file is YAML, dotted keys to a range or a set of choices:

    controller.kp: {low: 1, high: 256, log: true}
    pi_zero: {low: 1, high: 256, log: true}   # ki = kp · this (the PI's zero, rad/s)
    observer.kind: {choices: [none, lugre]}
    observer.gain: {low: 0.005, high: 64, log: true}        # searched where the kind is not none
    encoder.estimator.bandwidth_hz: {low: 5, high: 200, log: true}

`pi_zero` is the one key that is not the config's: the PI's zero, which keeps
the integral action in proportion as kp moves (a log-uniform search over kp and ki alone
spends most trials on integrators far too slow or too fast for their kp).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rtctl.app import preflight
from rtctl.config import RunConfig
from rtctl.config.loading import load_config_values, read_yaml
from rtctl.core.estimators import MAX_BANDWIDTH_PERIODS, default_bandwidth
from rtctl.errors import ConfigError

PI_ZERO = "pi_zero"
OBSERVER_GAIN = "observer.gain"
OBSERVER_KIND = "observer.kind"
BANDWIDTH = "encoder.estimator.bandwidth_hz"
EDGE_SHARE = 0.05  # a winner within this share of a range's (log) width of a bound: at the edge


@dataclass(frozen=True)
class Dimension:
    key: str
    low: float = math.nan
    high: float = math.nan
    log: bool = False
    integer: bool = False
    choices: tuple[Any, ...] = ()

    def at_edge(self, value: Any) -> str | None:
        """'low' or 'high' where `value` sits within EDGE_SHARE of that bound."""
        if self.choices or not isinstance(value, (int, float)):
            return None
        f = math.log if self.log else float
        span = f(self.high) - f(self.low)
        where = (f(value) - f(self.low)) / span if span > 0 else 0.5
        return "low" if where <= EDGE_SHARE else ("high" if where >= 1 - EDGE_SHARE else None)


@dataclass(frozen=True)
class Space:
    dimensions: tuple[Dimension, ...]

    def names(self) -> list[str]:
        return [d.key for d in self.dimensions]

    def get(self, key: str) -> Dimension | None:
        return next((d for d in self.dimensions if d.key == key), None)


def _error(key: str, expected: str, found: object) -> ConfigError:
    return ConfigError(f"autotune.space.{key}" if key else "autotune.space", expected, found)


def config_values(params: Mapping[str, Any]) -> dict[str, Any]:
    """A trial's parameters as config keys: ki from kp and the zero; the observer's gain
    dropped where the trial chose no observer."""
    values = dict(params)
    if PI_ZERO in values:
        values["controller.ki"] = float(values.pop(PI_ZERO)) * float(values["controller.kp"])
    if values.get(OBSERVER_KIND) == "none":
        values.pop(OBSERVER_GAIN, None)
    return values


def default_space(config: RunConfig) -> Space:
    """kp and the PI's zero; the observer among none and the config's kind, with its gain;
    the estimator's bandwidth around its derived default where the loop estimates."""
    dims = [
        Dimension("controller.kp", 0.5, 512.0, log=True),
        Dimension(PI_ZERO, 0.25, 512.0, log=True),
    ]
    kinds = ("none",) if config.observer.kind == "none" else ("none", config.observer.kind)
    dims.append(Dimension(OBSERVER_KIND, choices=kinds))
    if config.observer.kind != "none":
        dims.append(Dimension(OBSERVER_GAIN, 0.002, 64.0, log=True))
    source = config.encoder.velocity_source
    if source in ("pll", "model"):
        rad_per_count = 2.0 * math.pi / config.encoder.counts_per_rev
        hz = default_bandwidth(source, rad_per_count, 1.0 / config.rate_hz) / (2.0 * math.pi)
        top = MAX_BANDWIDTH_PERIODS * config.rate_hz / (2.0 * math.pi)  # the estimator's cap
        dims.append(Dimension(BANDWIDTH, hz / 4.0, min(4.0 * hz, top), log=True))
    return Space(tuple(dims))


def read_space(path: Path) -> Space:
    raw = read_yaml(path, "autotune")
    if not isinstance(raw, dict) or not raw:
        raise _error("", "a mapping of dotted keys to {low, high, log} or {choices}", raw)
    return Space(tuple(_dimension(str(k), v) for k, v in raw.items()))


def _dimension(key: str, spec: object) -> Dimension:
    if not isinstance(spec, dict):
        raise _error(key, "{low, high, log} or {choices: [...]}", spec)
    unknown = [k for k in spec if k not in ("low", "high", "log", "choices")]
    if unknown:
        raise _error(f"{key}.{unknown[0]}", "one of low, high, log, choices", unknown[0])
    if "choices" in spec:
        choices = spec["choices"]
        if not isinstance(choices, list) or not choices or len(spec) > 1:
            raise _error(key, "choices: a non-empty list (and nothing else)", spec)
        return Dimension(key, choices=tuple(choices))
    low, high, log = spec.get("low"), spec.get("high"), spec.get("log", False)
    numbers = all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in (low, high))
    if not numbers or not isinstance(log, bool):
        raise _error(key, "numbers low and high (and log: true or false)", spec)
    assert isinstance(low, (int, float)) and isinstance(high, (int, float))
    if not low < high or (log and low <= 0):
        raise _error(key, "low < high (and low > 0 on a log scale)", spec)
    integer = isinstance(low, int) and isinstance(high, int)
    return Dimension(key, float(low), float(high), log=log, integer=integer)


def check_space(space: Space, layers: list[Path], base: dict[str, Any]) -> None:
    """Every bound and every choice through the schema and the pre-flight checks, one
    dimension at a time at the others' defaults: a key the config does not have or a range
    the schema refuses is the schema's one line before anything runs."""
    if not space.dimensions:
        raise _error("", "at least one setting to search", {})
    keys = space.names()
    if PI_ZERO in keys and "controller.kp" not in keys:
        raise _error(PI_ZERO, "controller.kp searched with it (ki = kp · this)", keys)
    for dim in space.dimensions:
        probes = list(dim.choices) if dim.choices else [dim.low, dim.high]
        for value in probes:
            if dim.integer:
                value = int(value)
            values = dict(base)
            if dim.key == PI_ZERO:
                kp = float(base.get("controller.kp", 4.0))
                values["controller.ki"] = kp * float(value)
            else:
                values[dim.key] = value
            if dim.key == OBSERVER_GAIN and values.get(OBSERVER_KIND) == "none":
                values[OBSERVER_KIND] = "lugre"
            preflight.check(load_config_values(layers, values))  # its error names the key
