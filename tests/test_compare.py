"""Comparing schemes over sweep rows: the best setting, means with t intervals, and ratios
paired by seed, against closed forms."""

from __future__ import annotations

import math

import pytest
from scipy.stats import t

from rtctl.offline.compare import best_setting, mean_interval, paired_ratio


def row(seed: int, value: float, kp: float = 4.0, stop: str = "completed") -> dict[str, object]:
    return {
        "reference.seed": seed,
        "true_mse": value,
        "controller.kp": kp,
        "status": "ok",
        "stop_reason": stop,
    }


def test_mean_interval_is_the_t_interval_of_the_mean() -> None:
    values = [1.0, 2.0, 4.0, 5.0]
    i = mean_interval(values)
    sd = math.sqrt(sum((v - 3.0) ** 2 for v in values) / 3)
    half = t.ppf(0.975, 3) * sd / 2
    assert (i.mean, i.n) == (3.0, 4)
    assert i.low == pytest.approx(3.0 - half) and i.high == pytest.approx(3.0 + half)
    assert math.isnan(mean_interval([2.0]).low) and mean_interval([2.0]).mean == 2.0


def test_a_paired_ratio_is_the_geometric_mean_over_shared_seeds() -> None:
    a = [row(s, v) for s, v in ((1, 1.0), (2, 10.0), (3, 0.1))]
    twice = [row(s, 2 * v) for s, v in ((1, 1.0), (2, 10.0), (3, 0.1))]
    r = paired_ratio(a, twice, "true_mse")
    assert r.mean == pytest.approx(2.0) and r.low == pytest.approx(2.0)  # no spread at all
    # ratios 1, 4 (seed 3 missing from b): geometric mean 2; the interval from their logs
    b = [row(1, 1.0), row(2, 40.0)]
    r = paired_ratio(a, b, "true_mse")
    assert r.mean == pytest.approx(2.0) and r.n == 2
    half = t.ppf(0.975, 1) * math.log(4.0) / math.sqrt(2) / math.sqrt(2)
    assert r.high == pytest.approx(2.0 * math.exp(half))
    # a run that stopped early is not a seed to compare on
    assert paired_ratio(a, [row(1, 1.0), row(2, 40.0, stop="velocity limit")], "true_mse").n == 1


def test_the_best_setting_must_complete_on_every_seed() -> None:
    rows = [
        row(1, 1.0, kp=4.0),
        row(2, 1.2, kp=4.0),
        row(1, 0.1, kp=32.0),  # far better on one seed ...
        row(2, 0.1, kp=32.0, stop="velocity 50 rad/s beyond the limit"),  # ... runs away on one
        row(1, 0.9, kp=8.0),
        row(2, 1.0, kp=8.0),
    ]
    assert best_setting(rows, ["controller.kp"], "true_mse") == (8.0,)
    with pytest.raises(ValueError, match=r"no setting of controller\.kp completed"):
        best_setting(rows[2:4], ["controller.kp"], "true_mse")
