"""The validation over many truths: its draw holds the stated ranges, its scoring of a case
(right, covered, a narrow miss) is the closed form, and the summary counts what it should."""

from __future__ import annotations

import math

import pytest

from rtctl.app.identify_sensitivity import TRACKING_TARGET, model_value
from rtctl.app.identify_validation import (
    Case,
    Sensing,
    draw_truths,
    exact_model,
    format_summary,
    mse_ratio,
    rig_sets,
    summary,
    swapped_names,
    validate,
    with_truth,
)


def test_a_sensing_reads_as_the_tools_take_it_and_sets_the_rig() -> None:
    assert Sensing.parse("65536:pll") == Sensing(65536, "pll")
    assert Sensing.parse("1024") == Sensing(1024, "model")
    with pytest.raises(ValueError):
        Sensing.parse("fine:pll")
    truth = draw_truths(seed=3, lugre=1, gms=0)[0]
    rig = rig_sets(truth, Sensing(4096, "model"))
    assert rig[-3:] == [
        "encoder.counts_per_rev=4096",
        "encoder.velocity_source=model",
        "observer.kind=lugre",
    ]


def test_the_draw_holds_the_stated_ranges_and_is_the_seed_s() -> None:
    truths = draw_truths(seed=3, lugre=40, gms=20)
    assert truths == draw_truths(seed=3, lugre=40, gms=20)
    assert truths != draw_truths(seed=4, lugre=40, gms=20)
    assert [t["kind"] for t in truths] == ["lugre"] * 40 + ["gms"] * 20
    for t in truths:
        assert 0.15 <= t["fs"] <= 0.6 and 0.5 <= t["fc"] / t["fs"] <= 0.95
        assert 0.004 <= t["vs"] <= 0.04 and 0.005 <= t["sigma2"] <= 0.05
        assert 300.0 <= t["sigma0"] <= 5000.0
        zeta = t["sigma1"] / (2.0 * math.sqrt(t["sigma0"] * 0.63))
        assert 0.1 <= zeta <= 1.0
        if t["kind"] == "gms":
            assert 10.0 <= t["gms.stiffness"] <= 100.0
            assert 0.01 <= t["gms.attraction"] <= 0.05


TRUTH = {"kind": "lugre", "fc": 0.3, "fs": 0.4, "vs": 0.01, "sigma2": 0.02}


def _case(counts: int, undetermined: tuple[str, ...] = (), **estimate: float) -> Case:
    values = {n: TRUTH[n] for n in ("fc", "fs", "vs", "sigma2")}
    values.update(estimate)
    return Case(
        dict(TRUTH),
        f"{counts} model",
        counts,
        estimate=values,
        interval={n: (v * 0.99, v * 1.01) for n, v in values.items()},
        determined="fs" not in undetermined,
        undetermined=undetermined,
        tracking_ratio=1.2,
        wall_s=40.0,
    )


def test_a_case_is_right_covered_or_a_narrow_miss_as_defined() -> None:
    fine = _case(4096, fs=0.41)  # 2.5 % off: within 3 %; its ±1 % interval misses
    assert fine.within("fs") and not fine.covered("fs")
    assert not fine.narrow_miss("fs")  # it misses by 0.0059, under twice its half-width 0.0041
    wrong = _case(4096, fs=0.42)  # misses by 0.0158, over twice its half-width 0.0042
    assert wrong.narrow_miss("fs") and not wrong.within("fs")
    assert _case(4096, vs=0.0114).within("vs") and not _case(4096, vs=0.0116).within("vs")
    coarse = _case(1024, fs=0.42)  # 5 % off: within twice 3 % at 1 024 counts
    assert coarse.within("fs") and not _case(4096, fs=0.42).within("fs")
    # at 1 024 counts a value said not determined is flagged, not counted wrong; that flag
    # excuses that value only, and nothing at a finer encoder
    flagged = _case(1024, undetermined=("fs", "vs"), fs=0.6, vs=0.02, fc=0.35)
    assert flagged.within("fs") and flagged.within("vs") and not flagged.within("fc")
    assert not flagged.within_tolerance("fs")
    assert not _case(4096, undetermined=("fs",), fs=0.6).within("fs")


def test_a_pooled_value_s_flag_is_its_negative_side_s_unless_written_apart() -> None:
    by_direction = {**TRUTH, "fc_negative": 0.25, "fs_negative": 0.35}
    pooled = _case(1024, undetermined=("fs",))
    pooled.truth = by_direction
    assert pooled.flagged("fs_negative") and not pooled.flagged("fc_negative")
    pooled.asymmetric = ("fs",)  # written apart: its own flag, which it lacks
    assert not pooled.flagged("fs_negative")


def test_the_summary_shows_flags_beside_the_share_within_at_the_coarsest_encoder() -> None:
    cases = [_case(1024), _case(1024, undetermined=("fs", "vs"), fs=0.6), _case(1024, fs=0.6)]
    _, row = summary(cases)
    assert row["fs"]["within"] == pytest.approx(2 / 3)
    assert row["fs"]["within_tolerance"] == pytest.approx(1 / 3)
    assert row["fs"]["not_determined"] == 1 and row["not_determined"] == 1


def test_the_summary_counts_shares_and_misses() -> None:
    cases = [_case(4096), _case(4096, fs=0.41), _case(4096, fs=0.5)]
    everything, row = summary(cases)
    assert everything["variant"] == "all" and everything["truths"] == 3
    assert row["truths"] == 3 and row["failed"] == 0
    assert row["fs"]["within"] == pytest.approx(2 / 3)
    assert row["fs"]["covered"] == pytest.approx(1 / 3)
    assert row["fs"]["narrow_misses"] == 1
    assert row["fc"]["covered"] == 1.0 and row["tracking_within"] == 1.0
    assert "4096 model, lugre, paper's curve: 3 truths" in format_summary([row])


def test_tracking_beyond_target_counts_in_the_issue_s_terms_only_where_a_value_is_named() -> None:
    poor, named, fine = _case(4096), _case(4096), _case(4096)
    poor.tracking_ratio = named.tracking_ratio = 3.0
    named.uncertain = ("vs",)
    _, row = summary([poor, named, fine])
    assert row["tracking_within"] == pytest.approx(1 / 3)
    assert row["tracking_within_or_named"] == pytest.approx(2 / 3)
    assert "uncertain value named in 67 %" in format_summary([row])


def test_the_summary_says_how_well_the_observer_check_tells_misses_from_the_rest() -> None:
    cases = [_case(4096) for _ in range(5)]
    for case, ratio, named in zip(
        cases, (3.0, 3.0, 1.0, 1.0, 1.0), (("vs",), (), ("fs",), (), ()), strict=True
    ):
        case.tracking_ratio, case.observer_named = ratio, named
    _, row = summary(cases)
    assert row["tracking_misses"] == 2
    assert row["misses_checked_named"] == pytest.approx(1 / 2)
    assert row["within_checked_named"] == pytest.approx(1 / 3)
    assert "observer check: names a value on 50 % of the 2 beyond 1.5×, and on 33 %" in (
        format_summary([row])
    )


def test_one_written_value_at_a_time_is_swapped_for_the_truth_s_and_nothing_else() -> None:
    truth = {"kind": "gms", "fs": 0.4, "fc": 0.3, "vs": 0.01, "gms.stiffness": 40.0}
    written = {"fs": 0.41, "fc": 0.3, "vs": 0.012, "stribeck_exponent": 1.6, "fc_negative": 0.28}
    written["gms"] = {"stiffness": 35.0, "attraction": 0.02}
    names = swapped_names(truth, written)
    # the truth's own, then δ (the truth has the paper's 2) and the side the truth lacks
    assert names == ["fs", "fc", "vs", "gms.stiffness", "stribeck_exponent", "fc_negative"]
    for name in names:
        model = with_truth(written, truth, name)
        expected = truth.get(name, 2.0 if name == "stribeck_exponent" else None)
        assert model_value(model, name) == expected
        others = [n for n in names if n != name]
        assert all(model_value(model, n) == model_value(written, n) for n in others)
    assert model_value(with_truth(written, truth, "gms.stiffness"), "gms.attraction") == 0.02
    assert written["gms"]["stiffness"] == 35.0  # the written model itself is not touched
    # a truth at the paper's δ written at it, the same both ways: nothing beyond its own
    assert swapped_names({"kind": "lugre", "fs": 0.4}, {"fs": 0.4, "stribeck_exponent": 2.0}) == [
        "fs"
    ]


def test_the_tracking_ratio_is_a_ratio_of_the_seeds_means_not_a_mean_of_their_ratios() -> None:
    # seed 1: 2× worse, seed 2: 4× better; the bad seed's mse dominates, as it does the run
    assert mse_ratio([2.0, 0.5], [1.0, 2.0]) == pytest.approx(2.5 / 3.0)
    assert mse_ratio([3.0], [1.5]) == pytest.approx(2.0)


def test_the_exact_model_nests_a_gms_contact_s_elements() -> None:
    truth = {"kind": "gms", "fs": 0.4, "gms.stiffness": 40.0, "gms.attraction": 0.02}
    assert exact_model(truth) == {
        "kind": "gms",
        "fs": 0.4,
        "gms": {"stiffness": 40.0, "attraction": 0.02},
    }
    assert exact_model({"kind": "lugre", "fs": 0.4}) == {"kind": "lugre", "fs": 0.4}


@pytest.mark.heavy
def test_a_drawn_truth_that_differs_by_direction_is_identified_both_ways() -> None:
    """The small validation: the first truth of the test's draw that differs by direction,
    identified at 4 096 counts with the model estimator, then closed-loop checked. Its
    directions differ by 3 % in Fc and Fs: beyond the intervals, so both are written and
    the observer takes them; σ1 from the bristles' damping ratio the ramps chose."""
    truth = draw_truths(seed=3, lugre=3, gms=0)[1]
    assert "fc_negative" in truth and "stribeck_exponent" not in truth
    case = validate(truth, Sensing(4096, "model"), seeds=1, duration_s=10.0)
    assert not case.error
    scored = {"fc", "fs", "vs", "sigma2", "fc_negative", "fs_negative", "sigma1"}
    assert set(case.estimate) == scored
    for name in ("fc", "fs", "sigma2", "fc_negative", "fs_negative", "sigma1"):
        assert case.within(name), (name, case.relative_error(name))
    for name in ("fs", "vs", "fc_negative", "fs_negative", "sigma1"):
        assert case.covered(name), (name, case.interval[name])
    assert case.determined and case.asymmetric == ("fc", "fs")
    assert case.tracking_ratio <= TRACKING_TARGET["lugre"]


@pytest.mark.heavy
def test_a_fine_encoder_splits_an_asymmetric_contact_on_the_staircase() -> None:
    """65 536 counts, the PLL estimator: the staircase resolves each direction's curve
    (here Fs− 9 % below Fs+, Fc− 15 % above Fc+), so each ramp is predicted from its own
    direction's and the staircase's values stand; vs and σ2 are the directions' combined, not
    one curve's through both (which missed vs by 2.8× and Fc by 15 %); every interval holds
    the truth."""
    truth = draw_truths(seed=3, lugre=8, gms=0)[7]
    assert "fc_negative" in truth
    case = validate(truth, Sensing(65536, "pll"), seeds=1, duration_s=10.0)
    assert not case.error
    assert case.path == "staircase" and case.determined and case.asymmetric == ("fc", "fs")
    for name in case.estimate:
        assert case.within(name), (name, case.relative_error(name))
        assert case.covered(name), (name, case.interval[name])
    assert case.tracking_ratio <= TRACKING_TARGET["lugre"]
