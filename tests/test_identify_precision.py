"""Which identified values the report names uncertain: wider than the precision identify is
held to, unbounded, or written not determined; the rest are not named."""

import math

import pytest

from rtctl.app.identify_precision import (
    PRECISION,
    UNDETERMINED_FACTOR,
    not_determined,
    reach,
    uncertain,
)
from rtctl.offline.identify_fit import SHAPE, half_width


def test_half_width_is_relative_and_unbounded_where_not_finite() -> None:
    assert half_width(0.4, (0.388, 0.412)) == pytest.approx(0.03)
    assert math.isinf(half_width(0.4, (math.nan, math.nan)))
    assert math.isinf(half_width(0.01, (-math.inf, 0.02)))


def test_values_wider_than_their_precision_or_not_determined_are_named() -> None:
    values = {"fc": 0.3, "fs": 0.4, "vs": 0.01, "sigma2": 0.02}
    intervals = {
        "fc": (0.297, 0.303),  # ±1 %: known
        "fs": (0.39, 0.41),  # ±2.5 %: known
        "vs": (0.008, 0.012),  # ±20 %: beyond vs's 15 %
        "sigma2": (math.nan, math.nan),  # no interval at all
    }
    notes = {"fs": "fitted to the staircase", "fc": "fitted to the staircase"}
    named = uncertain(values, intervals, notes)
    assert set(named) == {"vs", "sigma2"}
    assert "±20 %" in named["vs"] and "unbounded" in named["sigma2"]
    # an Fs written not determined is named whatever its interval
    flagged = uncertain(values, intervals, {"fs": "NOT DETERMINED (the ramps disagree)"})
    assert "fs" in flagged and "not determined" in flagged["fs"]
    # a value just inside its precision is not named; just outside it is
    edge = {"vs": 0.01}
    inside = 0.01 * (1.0 - 0.99 * PRECISION["vs"]), 0.01 * (1.0 + 0.99 * PRECISION["vs"])
    outside = 0.01 * (1.0 - 1.01 * PRECISION["vs"]), 0.01 * (1.0 + 1.01 * PRECISION["vs"])
    assert uncertain(edge, {"vs": inside}, {}) == {}
    assert set(uncertain(edge, {"vs": outside}, {})) == {"vs"}


def test_a_stribeck_exponent_the_data_leave_loose_is_named() -> None:
    """δ kept at the paper's 2 with every plausible exponent as its interval (a coarse
    encoder's staircase) is named: an observer with it tracked a contact of δ 2.6 at 2.1x
    the exact one's error while every other value was within its precision."""
    known = {"fc": 0.3, "fs": 0.4, "vs": 0.01, "sigma2": 0.02}
    tight = {name: (0.99 * value, 1.01 * value) for name, value in known.items()}
    loose = uncertain({**known, SHAPE: 2.0}, {**tight, SHAPE: (0.5, 4.0)}, {})
    assert set(loose) == {SHAPE} and "±88 %" in loose[SHAPE]
    fitted = uncertain({**known, SHAPE: 2.6}, {**tight, SHAPE: (2.5, 2.7)}, {})
    assert fitted == {}


def test_a_value_kept_from_the_config_is_named_and_sigma1_is_held_to_its_precision() -> None:
    """A GMS contact's attraction, which no experiment reaches, is named whatever the rest;
    LuGre's σ1 from a damping ratio the edges left anywhere in 0.1-1 is named, one known to
    the factor of 2 its model floor leaves (±75 %, σ0's interval on top) is not."""
    from rtctl.app.identify_precision import NOT_IDENTIFIED

    notes = {"gms.attraction": NOT_IDENTIFIED, "gms.stiffness": "measured"}
    assert set(uncertain({}, {}, notes)) == {"gms.attraction"}
    loose = uncertain({"sigma1": 20.0}, {"sigma1": (8.0, 80.0)}, {})
    assert set(loose) == {"sigma1"} and "±180 %" in loose["sigma1"]
    assert uncertain({"sigma1": 20.0}, {"sigma1": (9.0, 48.0)}, {}) == {}


def test_a_lopsided_interval_is_judged_by_its_farther_side() -> None:
    """An Fs written 3.5 % low with the interval reaching from 0.1 % below it to 4 % above
    (a half-width of 2 %, inside the ±3 %): the truth may lie 4 % off, so Fs is named."""
    values = {"fs": 0.474}
    lopsided = (0.474 * 0.999, 0.474 * 1.04)
    assert half_width(0.474, lopsided) < PRECISION["fs"]
    assert reach(0.474, lopsided) == pytest.approx((0.001, 0.04))
    named = uncertain(values, {"fs": lopsided}, {})
    assert set(named) == {"fs"} and "−0 %/+4 %" in named["fs"]
    # the same width centred on the value is not named
    assert uncertain(values, {"fs": (0.474 * 0.98, 0.474 * 1.02)}, {}) == {}
    # a value outside its own interval reaches to the far end, the near side not at all
    assert reach(1.0, (1.01, 1.05)) == pytest.approx((0.0, 0.05))
    assert math.isinf(reach(0.0, (-1.0, 1.0))[0])


def test_a_value_reaching_beyond_twice_its_precision_is_said_not_determined() -> None:
    """Uncertain between one and UNDETERMINED_FACTOR times its precision; beyond, or written
    not determined, the report says the experiments did not determine it."""
    values = {"fs": 0.4, "vs": 0.01, "fc": 0.3, "sigma2": 0.02}
    just_over = 1.01 * UNDETERMINED_FACTOR * PRECISION["vs"]
    just_under = 0.99 * UNDETERMINED_FACTOR * PRECISION["vs"]
    intervals = {
        "vs": (0.01 * (1.0 - just_over), 0.01 * 1.05),  # reaches beyond twice below only
        "fs": (0.4 * (1.0 - 0.99 * UNDETERMINED_FACTOR * PRECISION["fs"]), 0.4),
        "fc": (0.297, 0.303),
        "sigma2": (0.02 * (1.0 - just_under / 5), 0.02 * (1.0 + just_under / 5)),
    }
    assert not_determined(values, intervals, {}) == ("vs",)
    named = uncertain(values, intervals, {})
    assert set(named) == {"vs", "fs", "sigma2"}
    assert named["vs"].startswith("not determined") and "twice the ±15 %" in named["vs"]
    assert not named["fs"].startswith("not determined")
    # a note saying the experiments contradict each other: not determined whatever its interval
    noted = {"fc": "NOT DETERMINED (the ramps disagree)"}
    assert not_determined(values, intervals, noted) == ("fc", "vs")
    # δ and σ1, judged on half-width: a factor of 2 on σ1 (±75 %) is inside twice ±100 %
    assert not_determined({"sigma1": 20.0}, {"sigma1": (10.0, 40.0)}, {}) == ()
    assert not_determined({"sigma1": 20.0}, {"sigma1": (2.0, 100.0)}, {}) == ("sigma1",)
    assert not_determined({"vs": 0.01}, {"vs": (math.nan, math.nan)}, {}) == ("vs",)
