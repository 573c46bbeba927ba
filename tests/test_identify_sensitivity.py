"""The observer check (rtctl.app.identify_sensitivity): the ends a value is tried at, and, on
the simulated rig, that a value whose interval reaches far makes the observer track worse
while one known exactly is not tried."""

from __future__ import annotations

import math
import re

import pytest

from rtctl.app import identify
from rtctl.app.identify_sensitivity import (
    TRACKING_TARGET,
    kept_valid,
    model_value,
    observer_sets,
    sensitivity,
    set_value,
)
from rtctl.config import load_config
from rtctl.config.schema import to_plain
from rtctl.errors import ConfigError

MODEL = {"fc": 0.28, "fs": 0.33, "vs": 0.01, "sigma2": 0.0176, "gms": {"attraction": 0.02}}


def test_an_end_is_tried_only_where_the_model_stays_one() -> None:
    assert kept_valid(MODEL, "fc", 0.35) == 0.33  # Fc no higher than Fs
    assert kept_valid(MODEL, "fs", 0.2) == 0.28  # Fs no lower than Fc
    assert kept_valid(MODEL, "fc", 0.2) == 0.2
    assert kept_valid(MODEL, "vs", -0.01) is None  # nothing positive left to try
    assert kept_valid(MODEL, "gms.attraction", 0.0) is None
    assert kept_valid(MODEL, "sigma2", -0.003) == 0.0
    assert kept_valid(MODEL, "vs", math.inf) is None
    assert kept_valid(MODEL, "fs_negative", 0.1) == 0.28  # no lower than Fc on its side
    assert kept_valid(MODEL, "stribeck_exponent", -1.07) == 0.5  # the plausible shapes'
    assert kept_valid(MODEL, "stribeck_exponent", 6.9) == 4.0
    sides = {**MODEL, "fc_negative": 0.2, "fs_negative": 0.25}
    assert kept_valid(sides, "fc_negative", 0.3) == 0.25
    assert kept_valid(sides, "fs_negative", 0.1) == 0.2
    assert kept_valid(sides, "fc", 0.31) == 0.31  # the negative side has its own values
    alone = {**MODEL, "fs_negative": 0.3}  # fc is the negative side's Coulomb friction too
    assert kept_valid(alone, "fc", 0.32) == 0.3


def test_a_value_set_by_its_dotted_name_is_read_back_and_the_model_given_is_not_touched() -> None:
    model = {**MODEL}
    set_value(model, "gms.attraction", 0.04)
    assert model_value(model, "gms.attraction") == 0.04
    assert MODEL["gms"] == {"attraction": 0.02}  # the nested section copied, not shared
    sets = observer_sets(model, "gms")
    assert sets["observer.kind"] == "gms"
    assert sets["observer.model.gms.attraction"] == 0.04
    assert sets["observer.model.vs"] == 0.01


def test_a_value_known_loosely_makes_the_observer_track_worse_one_known_exactly_is_not_tried() -> (
    None
):
    # the paper's scenario, as the validation senses it at 4 096 counts: vs three times
    # the truth's tracked 5.9x worse, a third of it 3.3x
    coarse = ["encoder.counts_per_rev=4096", "encoder.velocity_source=model"]
    config = load_config(None, ["duration_s=20", "observer.kind=lugre", *coarse])
    written = to_plain(config.observer.model)  # an observer model, as identify writes one
    vs = written["vs"]
    intervals = {"vs": (vs / 3.0, vs * 3.0), "sigma2": (written["sigma2"],) * 2}
    found = sensitivity(config, "lugre", written, intervals, seeds=1)
    assert set(found.ratio) == {"vs"}  # σ2's interval is its value: nothing to try
    assert found.ratio["vs"] > TRACKING_TARGET["lugre"]
    assert found.at["vs"] == pytest.approx(vs / 3.0) or found.at["vs"] == pytest.approx(3 * vs)
    assert found.beyond("lugre") == {"vs": found.ratio["vs"]}


def test_the_observer_check_is_off_at_zero_seeds_and_for_a_static_model() -> None:
    off = load_config(None, ["identify.observer_seeds=0"])
    on = load_config(None, [])
    named: dict[str, str] = {}
    assert identify._observer_check(off, "lugre", {}, {}, named, print) is None
    assert identify._observer_check(on, "stribeck", {}, {}, named, print) is None
    assert named == {}


@pytest.mark.parametrize(
    ("value", "expected"),
    [
        ("-1", "identify.observer_seeds: expected an integer >= 0"),
        ("1.5", "identify.observer_seeds: expected an integer"),
        ("two", "identify.observer_seeds: expected an integer"),
    ],
)
def test_a_bad_observer_check_setting_stops_before_anything_moves(
    value: str, expected: str
) -> None:
    with pytest.raises(ConfigError, match=re.escape(expected)):
        load_config(None, [f"identify.observer_seeds={value}"])
