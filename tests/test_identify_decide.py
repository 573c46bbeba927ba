"""Which Fs and vs `rtctl identify` writes, and whether it says they are determined: the
decision is a pure function of each path's evidence, so each branch is pinned here."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from rtctl.offline import identify_fit as fit
from rtctl.offline.identify_decide import (
    REJECT_RATIO,
    PathChoice,
    PathEvidence,
    benefit,
    decide,
    hull,
    overshoot,
    with_staircase_vs,
)


def evidence(name: str, fs: float, cross: float | None, scale: float | None) -> PathEvidence:
    half = 0.01 * fs
    return PathEvidence(
        name=name,
        fs=fs,
        vs=0.01,
        fc=0.28,
        interval={"fs": (fs - half, fs + half), "vs": (0.009, 0.011)},
        cross=cross,
        scale=scale,
    )


STAIRCASE = PathChoice("staircase", 3, "the staircase pins Fs and vs down")
BREAKAWAY = PathChoice("breakaway", 0, "the staircase held 0 resolved level(s) below 2·vs")


def test_two_paths_that_stand_widen_the_interval_to_both() -> None:
    paths = {
        "staircase": evidence("staircase", 0.33, cross=1.5, scale=1.0),
        "breakaway": evidence("breakaway", 0.34, cross=1.2, scale=1.0),
    }
    d = decide(STAIRCASE, paths)
    assert (d.path, d.fs, d.determined) == ("staircase", 0.33, True)
    assert d.interval["fs"] == pytest.approx((0.33 * 0.99, 0.34 * 1.01))
    assert all("stands" in line for line in d.findings)


def test_a_standing_staircase_gives_way_to_standing_ramps_whose_fs_is_the_sharper() -> None:
    # the staircase's Fs widened by its own bias to ±4.1 %, the ramps' ±0.5 %: both stand
    stair = dataclasses.replace(
        evidence("staircase", 0.482, cross=1.5, scale=1.0), interval={"fs": (0.4622, 0.5018)}
    )
    stair = dataclasses.replace(stair, interval={**stair.interval, "vs": (0.009, 0.011)})
    ramps = dataclasses.replace(
        evidence("breakaway", 0.5, cross=1.2, scale=1.0),
        interval={"fs": (0.4975, 0.5025), "vs": (0.008, 0.012)},
    )
    d = decide(STAIRCASE, {"staircase": stair, "breakaway": ramps})
    assert (d.path, d.fs, d.determined) == ("breakaway", 0.5, True)
    assert any("breakaway taken" in line and "±0.5 %" in line for line in d.findings)
    assert d.interval["fs"] == (0.4622, 0.5025)  # still both paths' (both stand)
    # the staircase's vs the sharper: written with the ramps' Fs, as for any breakaway path
    assert (d.vs, d.vs_path) == (0.01, "staircase")
    # the staircase's Fs within ±3 % pins it down, however sharp the ramps'
    pinned = dataclasses.replace(stair, interval={**stair.interval, "fs": (0.4676, 0.4964)})
    assert decide(STAIRCASE, {"staircase": pinned, "breakaway": ramps}).path == "staircase"
    # ... as does each direction's within ±3 % where the staircase splits them, its pooled
    # interval spanning both directions' Fs
    split = dataclasses.replace(stair, fs_share=0.012)
    assert split.pins_fs_to() == 0.012 and stair.pins_fs_to() == pytest.approx(0.0411, abs=1e-4)
    assert decide(STAIRCASE, {"staircase": split, "breakaway": ramps}).path == "staircase"
    assert (
        decide(
            STAIRCASE, {"staircase": dataclasses.replace(stair, fs_share=0.05), "breakaway": ramps}
        ).path
        == "breakaway"
    )
    # the ramps' Fs no sharper, or the ramps rejected: the staircase preferred stays
    loose = dataclasses.replace(ramps, interval={**ramps.interval, "fs": (0.45, 0.55)})
    assert decide(STAIRCASE, {"staircase": stair, "breakaway": loose}).path == "staircase"
    wrong = dataclasses.replace(ramps, cross=REJECT_RATIO * 1.01)
    assert decide(STAIRCASE, {"staircase": stair, "breakaway": wrong}).path == "staircase"
    # a staircase rejected is not taken back for a sharp Fs of its own
    sharp = dataclasses.replace(stair, interval={**stair.interval, "fs": (0.481, 0.483)})
    rejected = dataclasses.replace(sharp, cross=REJECT_RATIO * 1.01)
    assert decide(BREAKAWAY, {"staircase": rejected, "breakaway": ramps}).path == "breakaway"


def test_vs_is_taken_from_a_standing_staircase_that_pins_it_down_better_than_the_ramps() -> None:
    stair = dataclasses.replace(
        evidence("staircase", 0.33, cross=1.5, scale=1.0),
        vs=0.016,
        interval={"fs": (0.31, 0.35), "vs": (0.015, 0.017)},  # Fs loose, vs ±6 %
    )
    ramps = dataclasses.replace(
        evidence("breakaway", 0.331, cross=1.2, scale=1.0),
        vs=0.032,
        interval={"fs": (0.3305, 0.3315), "vs": (0.02, 0.05)},  # vs ±47 %
    )
    d = decide(BREAKAWAY, {"staircase": stair, "breakaway": ramps})
    assert (d.path, d.fs, d.vs, d.vs_path) == ("breakaway", 0.331, 0.016, "staircase")
    assert d.interval["vs"] == (0.015, 0.05)  # both paths', as for any two that stand
    assert any("vs from the staircase path" in line for line in d.findings)
    # the ramps' vs the sharper: theirs stays; the staircase rejected: never its vs
    sharp = dataclasses.replace(ramps, interval={**ramps.interval, "vs": (0.031, 0.033)})
    assert decide(BREAKAWAY, {"staircase": stair, "breakaway": sharp}).vs == 0.032
    wrong = dataclasses.replace(stair, cross=REJECT_RATIO * 1.01)
    kept = decide(BREAKAWAY, {"staircase": wrong, "breakaway": ramps})
    assert (kept.vs, kept.vs_path) == (0.032, "")
    # a staircase written (its Fs pinned within ±3 %) keeps its own vs whatever the ramps'
    pinned = dataclasses.replace(stair, interval={**stair.interval, "fs": (0.3299, 0.3301)})
    assert decide(STAIRCASE, {"staircase": pinned, "breakaway": sharp}).vs == 0.016


def test_the_preferred_path_rejected_hands_over_to_the_other() -> None:
    paths = {
        "staircase": evidence("staircase", 0.5, cross=REJECT_RATIO * 1.01, scale=1.0),
        "breakaway": evidence("breakaway", 0.33, cross=REJECT_RATIO * 0.99, scale=1.0),
    }
    d = decide(STAIRCASE, paths)
    assert (d.path, d.fs, d.determined) == ("breakaway", 0.33, True)
    assert d.interval["fs"] == pytest.approx((0.33 * 0.99, 0.33 * 1.01))  # the rejected: out
    assert any(line.startswith("staircase") and "rejected" in line for line in d.findings)
    assert any("breakaway taken" in line for line in d.findings)


def test_fs_below_fc_is_rejected_whatever_it_predicts() -> None:
    paths = {
        "staircase": evidence("staircase", 0.2, cross=None, scale=None),
        "breakaway": evidence("breakaway", 0.33, cross=None, scale=None),
    }
    d = decide(STAIRCASE, paths)
    assert d.path == "breakaway"
    assert any("below Fc" in line for line in d.findings)
    assert any("not tested" in line for line in d.findings)


def test_contradicting_experiments_write_the_better_predictor_flagged() -> None:
    paths = {
        "staircase": evidence("staircase", 0.40, cross=50.0, scale=1.0),
        "breakaway": evidence("breakaway", 0.33, cross=math.inf, scale=1.0),
    }
    d = decide(BREAKAWAY, paths)
    assert (d.path, d.determined) == ("staircase", False)
    assert d.interval["fs"] == pytest.approx((0.33 * 0.99, 0.40 * 1.01))
    assert any("not determined" in line for line in d.findings)


def test_contradicting_experiments_keep_the_preferred_path_unless_far_worse() -> None:
    """Both rejected: the preferred path's values are written (flagged) while it predicts
    within REJECT_RATIO of the other's prediction; beyond, the better predictor's."""
    close = {
        "staircase": evidence("staircase", 0.40, cross=23.0, scale=1.0),
        "breakaway": evidence("breakaway", 0.33, cross=20.0, scale=1.0),
    }
    d = decide(STAIRCASE, close)
    assert (d.path, d.fs, d.determined) == ("staircase", 0.40, False)
    far = {**close, "staircase": evidence("staircase", 0.40, cross=61.0, scale=1.0)}
    assert decide(STAIRCASE, far).path == "breakaway"


def test_of_paths_all_rejected_one_whose_fs_the_ramps_make_impossible_is_not_written() -> None:
    """The preferred staircase predicts as well as the breakaway fit, but its Fs is over
    twice the command the ramps' loads slid at; the breakaway's Fs is not: the breakaway's
    is written (flagged), though preferred and close it would otherwise be kept."""
    ramps = {"first_motion": 0.30, "slid_at": 0.46}
    runaway = dataclasses.replace(evidence("staircase", 1.0, 20.0, 1.0), **ramps)
    plausible = dataclasses.replace(evidence("breakaway", 0.47, 20.0, 1.0), **ramps)
    assert runaway.impossible() is not None and plausible.impossible() is None
    d = decide(STAIRCASE, {"staircase": runaway, "breakaway": plausible})
    assert (d.path, d.fs, d.determined) == ("breakaway", 0.47, False)
    # where every path's Fs is impossible, the rule among them is the usual one
    both = {"staircase": runaway, "breakaway": dataclasses.replace(runaway, name="breakaway")}
    assert decide(STAIRCASE, both).path == "staircase"


def test_fs_not_determined_has_an_interval_reaching_what_the_ramps_allow() -> None:
    """Both paths rejected on prediction, each sure of its own Fs (±1 %): the truth may be
    neither's, so the interval written reaches the ramps' bounds, first motion (0.33, less
    its 5 %) to twice where the loads slid (0.35)."""
    ramps = {"first_motion": 0.33, "slid_at": 0.35}
    paths = {
        "staircase": dataclasses.replace(evidence("staircase", 0.40, 20.0, 1.0), **ramps),
        "breakaway": dataclasses.replace(evidence("breakaway", 0.42, 20.0, 1.0), **ramps),
    }
    d = decide(STAIRCASE, paths)
    assert not d.determined and d.fs == 0.40
    assert d.interval["fs"] == pytest.approx((0.33 / 1.05, 0.70))
    assert d.interval["vs"] == pytest.approx((0.009, 0.011))  # the ramps bound Fs alone
    # determined, the interval is the paths' own
    sure = {**paths, "staircase": dataclasses.replace(paths["staircase"], cross=1.0)}
    assert decide(STAIRCASE, sure).interval["fs"] == pytest.approx((0.40 * 0.99, 0.40 * 1.01))


def test_a_path_whose_fit_did_not_settle_is_written_not_determined() -> None:
    unsettled = PathEvidence(
        "breakaway", 0.3, 0.01, 0.28, {"fs": (0.28, 2.8), "vs": (1e-4, 1.0)}, None, None, False
    )
    d = decide(BREAKAWAY, {"breakaway": unsettled})
    assert (d.path, d.determined) == ("breakaway", False)
    assert d.interval["fs"] == (0.28, 2.8)  # the range searched, not a tight interval
    assert any("did not converge" in line for line in d.findings)


def test_an_interval_no_fit_could_bound_is_written_unbounded_not_as_a_point() -> None:
    """A breakaway fit whose Jacobian could not bound Fs or vs (a GMS ramp at 1 024 counts):
    the decision's intervals are unbounded, never the point [Fs, Fs] the value alone gives."""
    loose = PathEvidence(
        "breakaway",
        0.49,
        0.065,
        0.41,
        {"fs": (-math.inf, math.inf), "vs": (math.nan, math.nan)},
        None,
        None,
    )
    d = decide(BREAKAWAY, {"breakaway": loose})
    assert d.determined
    assert d.interval["fs"] == (-math.inf, math.inf)
    assert d.interval["vs"] == (-math.inf, math.inf)


def test_a_hull_holds_every_interval_and_reads_a_non_finite_end_as_unbounded() -> None:
    assert hull((1.0, 2.0), (0.5, 1.5), (3.0, 3.0)) == (0.5, 3.0)
    assert hull((1.0, 2.0), (math.nan, 1.5)) == (-math.inf, 2.0)
    assert hull((1.0, 2.0), (1.5, math.inf)) == (1.0, math.inf)
    lo, hi = hull()
    assert math.isnan(lo) and math.isnan(hi)


def test_fs_the_ramps_first_motion_contradicts_is_rejected_and_the_written_one_bounded() -> None:
    """The ramps first moved at |u| = 0.33 and slid at 0.34: an Fs below the first (a slow
    ramp cannot hold a contact beyond Fs) or over twice the second (a fit run off where Fs
    hardly acts) is rejected; with neither path standing, the Fs written is kept within
    those bounds, flagged."""
    ramps = {"first_motion": 0.33, "slid_at": 0.34}
    low = dataclasses.replace(evidence("staircase", 0.30, 1.0, 1.0), **ramps)
    high = dataclasses.replace(evidence("breakaway", 1.2, None, None), **ramps)
    assert "below the command the ramps first moved at" in (low.verdict() or "")
    assert "over 2× the command the ramps' loads slid at" in (high.verdict() or "")
    d = decide(BREAKAWAY, {"staircase": low, "breakaway": high})
    assert not d.determined
    # the better predictor (the staircase) written, its Fs raised to the lower bound
    assert d.path == "staircase" and d.fs == pytest.approx(0.33 / 1.05)
    assert any("kept within what the ramps allow" in line for line in d.findings)
    assert d.interval["fs"][0] <= d.fs <= d.interval["fs"][1]
    fine = dataclasses.replace(evidence("breakaway", 0.34, None, None), **ramps)
    assert fine.verdict() is None
    # the ramp's rise while the load took up its travel lowers the bound by as much
    risen = dataclasses.replace(low, overshoot=0.33 - 0.30 * 1.05 + 1e-9)
    assert risen.verdict() is None
    assert dataclasses.replace(low, overshoot=0.33 - 0.30 * 1.05 - 1e-6).verdict() is not None


def test_a_ramp_rises_past_fs_by_the_closed_form_of_a_load_taking_up_its_travel() -> None:
    """J·ẍ = r·t from rest: x = r·t³/(6J); at x = d the ramp has risen r·t."""
    inertia, travel, rate = 0.63, 1e-3, 0.02
    t = (6.0 * inertia * travel / rate) ** (1.0 / 3.0)
    assert rate * t**3 / (6.0 * inertia) == pytest.approx(travel)
    assert overshoot(inertia, travel, rate) == pytest.approx(rate * t)
    assert overshoot(inertia, 8.0 * travel, rate) == pytest.approx(2.0 * rate * t)


def test_a_value_is_tested_inside_its_interval_but_no_further_than_half_of_it() -> None:
    assert benefit(0.01, (0.009, 0.012)) == (0.009, 0.012)
    assert benefit(0.01, (-600.0, 640.0)) == pytest.approx((0.005, 0.015))  # pinned nothing
    assert benefit(0.01, (math.nan, math.nan)) is None
    assert benefit(0.01, (0.02, 0.03)) is None  # nothing to move in: tested as it is


def _exact_levels(curve: np.ndarray, exponent: float) -> list[fit.Level]:
    """Staircase levels on the curve exactly, both ways, the plant's B/b = 0.1 added."""
    speeds = [s * v for v in np.geomspace(0.002, 1.0, 10) for s in (1.0, -1.0)]
    return [
        fit.Level(
            v, v, float(fit.static_curve(curve, np.array([v]), exponent)[0]) + 0.1 * v, 100, 5.0
        )
        for v in speeds
    ]


def test_the_ramps_fs_is_written_with_the_vs_the_staircase_s_levels_give_at_that_fs() -> None:
    # a contact of δ 0.5 whose staircase fit put Fs 5 % high and vs, along its trade-off
    # with Fs, 14 % low: the ramps' Fs is the truth's, the staircase's vs the sharper
    truth = np.array([0.29, 0.52, 0.0055, 0.0116])
    levels = _exact_levels(truth, 0.5)
    stair = dataclasses.replace(
        evidence("staircase", 0.547, cross=1.0, scale=1.0),
        vs=0.0047,
        interval={"fs": (0.50, 0.59), "vs": (0.0045, 0.0049)},
    )
    ramps = dataclasses.replace(
        evidence("breakaway", 0.52, cross=None, scale=None),
        vs=0.0053,
        interval={"fs": (0.518, 0.522), "vs": (0.004, 0.007)},
    )
    d = decide(BREAKAWAY, {"staircase": stair, "breakaway": ramps})
    assert (d.fs, d.vs, d.vs_path) == (0.52, 0.0047, "staircase")
    refitted = with_staircase_vs(d, levels, 0.1, 0.5)
    assert refitted.vs == pytest.approx(0.0055, rel=1e-6)  # the levels' own, at Fs 0.52
    assert (refitted.fs, refitted.interval, refitted.vs_path) == (d.fs, d.interval, "staircase")
    assert "refitted with the ramps' Fs 0.52 held" in refitted.findings[-1]
    # a vs the ramps' own: nothing to refit
    sharp = dataclasses.replace(ramps, interval={**ramps.interval, "vs": (0.0052, 0.0054)})
    own = decide(BREAKAWAY, {"staircase": stair, "breakaway": sharp})
    assert with_staircase_vs(own, levels, 0.1, 0.5) is own
    # the levels at that Fs give a vs outside every standing path's interval: not theirs
    # (a contact of vs 0.02 is no curve of either path); the staircase's own is kept
    far = _exact_levels(np.array([0.29, 0.52, 0.02, 0.0116]), 0.5)
    assert with_staircase_vs(d, far, 0.1, 0.5) is d
