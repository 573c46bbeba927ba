"""Comparing schemes over a sweep's rows: the best setting of each group, means with their
95 % intervals over seeds, and paired ratios (two schemes on the same seeds, so the reference
noise each seed draws cancels out of the comparison)."""

from __future__ import annotations

import math
import statistics
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

Row = dict[str, Any]


def t95(n: int) -> float:
    """Student's t for a two-sided 95 % interval from n samples."""
    from scipy.stats import t

    return float(t.ppf(0.975, n - 1))


@dataclass(frozen=True)
class Interval:
    mean: float
    low: float
    high: float
    n: int

    def text(self, fmt: str = ".3g") -> str:
        if math.isnan(self.low):
            return f"{self.mean:{fmt}}"
        return f"{self.mean:{fmt}} [{self.low:{fmt}}, {self.high:{fmt}}]"


def mean_interval(values: Sequence[float]) -> Interval:
    """Mean and the t interval of the mean (nan bounds from fewer than two values)."""
    n = len(values)
    if n == 0:
        return Interval(math.nan, math.nan, math.nan, 0)
    mean = statistics.fmean(values)
    if n < 2:
        return Interval(mean, math.nan, math.nan, n)
    half = t95(n) * statistics.stdev(values) / math.sqrt(n)
    return Interval(mean, mean - half, mean + half, n)


def paired_ratio(a: Iterable[Row], b: Iterable[Row], metric: str) -> Interval:
    """How many times b's metric is a's, seed by seed: the geometric mean of b/a over the
    seeds both have, with the t interval of the mean log ratio (taken back by exp). Below 1
    with the whole interval below 1: b is better, beyond the seeds' spread."""
    by_seed = {r["reference.seed"]: r[metric] for r in a if _usable(r, metric)}
    logs = [
        math.log(r[metric] / by_seed[r["reference.seed"]])
        for r in b
        if _usable(r, metric) and r["reference.seed"] in by_seed
    ]
    m = mean_interval(logs)
    return Interval(math.exp(m.mean), math.exp(m.low), math.exp(m.high), m.n)


def _usable(row: Row, metric: str) -> bool:
    value = row.get(metric)
    return (
        row.get("status") == "ok"
        and row.get("stop_reason") == "completed"
        and isinstance(value, (int, float))
        and value > 0
        and math.isfinite(value)
    )


def best_setting(rows: Iterable[Row], choice: Sequence[str], metric: str) -> tuple[Any, ...]:
    """The values of the `choice` keys whose rows have the lowest mean metric over seeds.
    A setting with any run that did not complete (a safe stop, a failure) cannot win: a
    gain that runs away on one seed is no candidate however well it does on the others."""
    groups: dict[tuple[Any, ...], list[Row]] = {}
    for r in rows:
        groups.setdefault(tuple(r.get(k) for k in choice), []).append(r)
    scored = {
        key: statistics.fmean(r[metric] for r in group)
        for key, group in groups.items()
        if all(_usable(r, metric) for r in group)
    }
    if not scored:
        raise ValueError(f"no setting of {', '.join(choice)} completed on every seed")
    return min(scored, key=lambda key: scored[key])
