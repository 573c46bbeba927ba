"""A GMS breakaway ramp fitted from the recording's start (rtctl.offline.identify_gms_ramp):
what the presliding sine's stiffness lets the fit search, the intervals' floors and bounds,
and, end to end, vs and the attraction from a soft contact's ramp."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from rtctl.app.identify import _attraction_from_ramps, _sine_stiffness, ramp_and_twin
from rtctl.app.identify_plan import presliding_experiment
from rtctl.app.run import execute
from rtctl.config import RunConfig, load_config
from rtctl.core.plant_model import plant_parameters
from rtctl.offline import identify_contact as contact
from rtctl.offline.breakaway_shape import SHAPE_MODEL_FACTOR
from rtctl.offline.identify_breakaway import (
    FLOORS_COUNTS,
    BreakawayFit,
    BreakawaySimulator,
    coarseness,
)
from rtctl.offline.identify_fit import PLAUSIBLE_SHAPES, SHAPE
from rtctl.offline.identify_gms_ramp import (
    ABOVE_BOUND,
    CLIMB_SLACK,
    GMS_MODEL_SHARE,
    MODEL_LOG_ATTRACTION,
    SINE_SLACK,
    STIFFEST,
    StiffnessEvidence,
    climb_stiffness,
    fit_gms_ramp,
    intervals,
    stretch_counts,
)
from tests.test_identify_ramps import COUNTS, GMS_TRUTH, Q  # a soft contact: the sine spans counts


def test_a_determined_sine_starts_the_grid_at_its_stiffness_inside_its_slackened_interval() -> None:
    sine = StiffnessEvidence(20.0, (18.0, 22.0), determined=True)
    lower, upper = sine.bounds()
    assert lower == pytest.approx(math.log10(18.0 / SINE_SLACK))
    assert upper == pytest.approx(math.log10(22.0 * SINE_SLACK))
    assert sine.starts() == (pytest.approx(math.log10(20.0)),)


def test_a_sine_inside_a_count_runs_the_grid_above_its_lower_bound_up_to_the_stiffest() -> None:
    bounded = StiffnessEvidence(math.inf, (30.0, math.inf), determined=False)
    lower, upper = bounded.bounds()
    assert (lower, upper) == (pytest.approx(math.log10(30.0 / SINE_SLACK)), STIFFEST)
    assert bounded.starts() == tuple(pytest.approx(math.log10(30.0 * m)) for m in ABOVE_BOUND)
    # a bound past the stiffest searched: every start at the stiffest, the box not empty
    past = StiffnessEvidence(math.inf, (400.0, math.inf), determined=False)
    lower, upper = past.bounds()
    assert lower < upper == STIFFEST
    assert set(past.starts()) == {STIFFEST}


def test_the_climb_s_stiffness_leads_the_grid_and_widens_the_box_the_sine_s_starts_kept() -> None:
    # the sine determined 9.5, tightly (a soft contact's, read low); the climb 10.7
    sine = StiffnessEvidence(9.5, (9.3, 9.75), determined=True, climb=10.7)
    lower, upper = sine.bounds()
    assert upper == pytest.approx(math.log10(10.7 * CLIMB_SLACK * SINE_SLACK))
    assert lower == pytest.approx(math.log10(9.3 / SINE_SLACK))
    assert sine.starts() == (pytest.approx(math.log10(10.7)), pytest.approx(math.log10(9.5)))
    # a sine's start within the climb's slack is not run twice
    close = StiffnessEvidence(10.5, (10.0, 11.0), determined=True, climb=10.7)
    assert close.starts() == (pytest.approx(math.log10(10.7)),)
    bounded = StiffnessEvidence(math.inf, (30.0, math.inf), determined=False, climb=45.0)
    assert bounded.starts()[0] == pytest.approx(math.log10(45.0))
    assert len(bounded.starts()) == len(ABOVE_BOUND)  # 30·1.5 = 45 dropped, 30 and 67.5 kept


def test_intervals_span_allowed_fits_no_narrower_than_the_model_s_all_searched_if_lost() -> None:
    best = np.array([0.40, 0.010, math.log10(20.0), 0.1, math.log10(0.02)])
    beside = best + np.array([0.001, 0.004, 0.0, 0.0, 0.5])  # vs and the attraction apart
    sd = np.zeros(5)
    lower = np.array([0.3, 1e-4, 1.0, -0.5, -2.3])
    upper = np.array([3.0, 1.0, 2.5, 0.5, -1.0])
    out = intervals(best, [best, beside], sd, (lower, upper))
    # Fs: the floor (±1 % of it) both ways, wider than the two fits' spread of 0.25 %
    floor = GMS_MODEL_SHARE["fs"] * 0.40
    assert out["fs"] == (pytest.approx(0.40 - floor), pytest.approx(0.40 + floor))
    # vs: the floor below, the fit beside above
    assert out["vs"] == (pytest.approx(0.010 * (1 - GMS_MODEL_SHARE["vs"])), pytest.approx(0.014))
    assert out["attraction"][0] == pytest.approx(0.02 / 10**MODEL_LOG_ATTRACTION)
    assert out["attraction"][1] == pytest.approx(0.02 * 10**0.5)  # the fit beside
    assert "start" not in out
    # the Jacobian's spread widens past the floors, up to the bounds searched
    spread = np.array([0.01, 0.0, 0.0, 0.0, 100.0])
    wide = intervals(best, [best], spread, (lower, upper))
    assert wide["fs"][0] == pytest.approx(0.40 - 1.959964 * 0.01, rel=1e-5)
    assert wide["attraction"] == (pytest.approx(10**-2.3), pytest.approx(0.1))
    # lost: the bounds searched, in the parameters' units
    lost = intervals(best, [best], sd, (lower, upper), threaded=False)
    assert lost["fs"] == (0.3, 3.0) and lost["vs"] == (1e-4, 1.0)
    assert lost["stiffness"] == (pytest.approx(10.0), pytest.approx(10**2.5))
    assert lost["attraction"] == (pytest.approx(10**-2.3), pytest.approx(0.1))


def test_a_coarser_encoder_s_floors_scale_with_its_count() -> None:
    """What one ramp cannot show grows with the count: at 1 024 counts four times the
    4 096-count floors on Fs, vs and the attraction (the stiffness's is the sine's and the
    climb's); no finer encoder's are narrower than those."""
    assert coarseness(2.0 * math.pi / 1024) == pytest.approx(4.0)
    assert coarseness(2.0 * math.pi / FLOORS_COUNTS) == pytest.approx(1.0)
    assert coarseness(2.0 * math.pi / 65536) == 1.0
    best = np.array([0.40, 0.010, math.log10(20.0), 0.1, math.log10(0.02)])
    sd = np.zeros(5)
    lower = np.array([0.3, 1e-4, 1.0, -0.5, -2.3])
    upper = np.array([3.0, 1.0, 2.5, 0.5, -1.0])
    fine = intervals(best, [best], sd, (lower, upper))
    coarse = intervals(best, [best], sd, (lower, upper), coarse=4.0)
    for name, value in (("fs", 0.40), ("vs", 0.010)):
        assert value - coarse[name][0] == pytest.approx(4.0 * (value - fine[name][0]))
        assert coarse[name][1] - value == pytest.approx(4.0 * (fine[name][1] - value))
    assert coarse["attraction"][0] == pytest.approx(0.02 / 10 ** (4.0 * MODEL_LOG_ATTRACTION))
    assert coarse["stiffness"] == fine["stiffness"]


def _soft_contact(tmp_path: Path) -> tuple[RunConfig, StiffnessEvidence, Path, Path]:
    """The soft GMS truth on the simulated rig (_contact)."""
    return _contact(tmp_path, GMS_TRUTH)


def _contact(
    tmp_path: Path, truth: dict[str, Any]
) -> tuple[RunConfig, StiffnessEvidence, Path, Path]:
    """A GMS truth on the simulated rig at COUNTS: its config, the presliding sine's
    stiffness, its slow positive ramp and that ramp's faster twin."""
    sets = [f"sim.friction.{k}={v}" for k, v in truth.items()]
    config = load_config(None, [*sets, f"encoder.counts_per_rev={COUNTS}", "observer.kind=gms"])
    plant = plant_parameters(config.plant)
    inertia = plant.inertia / plant.input_gain
    fc = truth["fc"]
    sine_path = tmp_path / "sine.mcap"
    execute(presliding_experiment(config, fc).config, sine_path)
    ident = config.identify
    pre = contact.presliding(sine_path, ident.sine_frequency_hz, ident.sine_share * fc, inertia, Q)
    slow, fast = ramp_and_twin(config, tmp_path)
    return config, _sine_stiffness(pre, config), slow, fast


@pytest.mark.heavy
def test_a_soft_gms_ramp_and_its_twin_give_vs_and_the_attraction_given_the_sine_s_stiffness(
    tmp_path: Path,
) -> None:
    """The presliding sine spans counts on this soft contact and pins its elements'
    stiffness; from there the slow ramp's edges with its faster twin's give vs within 15 %
    and Fs within 1 %, move the attraction off the config's 0.025 to an interval holding
    the truth's 0.013."""
    config, sine, slow, fast = _soft_contact(tmp_path)
    assert sine.determined
    plant = plant_parameters(config.plant)
    elements = config.observer.model.gms
    fc = GMS_TRUTH["fc"]
    # the climb below Fc crosses counts with every element stuck: it reads the stiffness
    climbed = climb_stiffness(slow, Q, fc, elements.elements)
    assert climbed == pytest.approx(GMS_TRUTH["gms.stiffness"], rel=0.02)
    found = fit_gms_ramp(
        slow, Q, fc, GMS_TRUTH["sigma2"], plant, elements, sine, companions=(fast,)
    )
    assert found.converged and found.rms < config.period_s  # both ramps' edges threaded
    assert (found.companions, found.contradicting) == (1, 0)  # the twin fitted with it
    assert found.fs == pytest.approx(GMS_TRUTH["fs"], rel=0.01)
    assert found.vs == pytest.approx(GMS_TRUTH["vs"], rel=0.15)
    lo, hi = found.interval["vs"]
    assert lo <= GMS_TRUTH["vs"] <= hi
    lo, hi = found.interval["attraction"]
    assert lo <= GMS_TRUTH["gms.attraction"] <= hi < elements.attraction


@pytest.mark.heavy
def test_a_twin_of_another_contact_is_reported_contradicting_and_the_ramp_fitted_alone(
    tmp_path: Path,
) -> None:
    """The soft contact's slow ramp with a "twin" recorded on a contact whose Fs is 15 %
    higher: no one contact threads both ramps' edges, so the ramp is fitted alone (as
    without the twin) and the twin counted as contradicting it, for the report to say."""
    config, sine, slow, _ = _soft_contact(tmp_path)
    other = tmp_path / "other"
    stronger = load_config(
        None,
        [
            *[f"sim.friction.{k}={v}" for k, v in GMS_TRUTH.items()],
            f"sim.friction.fs={1.15 * GMS_TRUTH['fs']}",
            f"encoder.counts_per_rev={COUNTS}",
        ],
    )
    _, fast = ramp_and_twin(stronger, other)
    plant = plant_parameters(config.plant)
    args = (Q, GMS_TRUTH["fc"], GMS_TRUTH["sigma2"], plant, config.observer.model.gms, sine)
    found = fit_gms_ramp(slow, *args, companions=(fast,))
    assert (found.companions, found.contradicting) == (0, 1)
    assert found.converged and found.rms < config.period_s  # the slow ramp's own edges
    assert found.fs == pytest.approx(GMS_TRUTH["fs"], rel=0.01)


def test_the_report_names_the_ramps_whose_twins_contradict_them() -> None:
    fit = BreakawayFit(0.36, 0.02, 10.0, 100, {"attraction": (0.01, 0.02)}, attraction=0.014)
    ramps = {
        "breakaway+": dataclasses.replace(fit, companions=1),
        "breakaway-": dataclasses.replace(fit, contradicting=1),
    }
    written: dict[str, Any] = {"gms": {"stiffness": 10.0}}
    notes: dict[str, str] = {}
    assert _attraction_from_ramps("gms", ramps, written, notes) == (0.01, 0.02)
    assert written["gms"]["attraction"] == pytest.approx(0.014)
    note = notes["gms.attraction"]
    assert "(2 ramp(s), 1 with its faster twin)" in note
    assert "breakaway-: the faster twin's edges" in note and "breakaway+:" not in note
    assert "contradict each other" in note
    notes.clear()
    _attraction_from_ramps("gms", {"breakaway+": ramps["breakaway+"]}, written, notes)
    assert "contradict" not in notes["gms.attraction"]


@pytest.mark.heavy
def test_a_stiff_gms_ramp_whose_sine_stays_in_a_count_is_fitted_above_the_sine_s_bound(
    tmp_path: Path,
) -> None:
    """4 096 counts, a stiff contact: the sine moves under three counts and only bounds the
    stiffness from below, and the ramp's first count is presliding (its edge swings seconds
    for a tenth of a count of where the load started; a local fit from Fs just above Fc
    settled with the edges missed by 0.37 s and vs 13x off). Searched on the grid above
    the sine's bound, from the recording's start, the fit threads the edges, Fs within 2 %,
    and vs and the stiffness inside their intervals, the stiffness above the sine's bound."""
    truth = {"fs": 0.5, "fc": 0.26, "vs": 0.012, "sigma2": 0.02}
    sets = [f"sim.friction.{k}={v}" for k, v in truth.items()]
    sets += ["sim.friction.kind=gms", "sim.friction.gms.stiffness=50"]
    sets += ["sim.friction.gms.attraction=0.015", f"encoder.counts_per_rev={COUNTS}"]
    config = load_config(None, [*sets, "observer.kind=gms"])
    plant = plant_parameters(config.plant)
    inertia = plant.inertia / plant.input_gain
    sine_path = tmp_path / "sine.mcap"
    execute(presliding_experiment(config, truth["fc"]).config, sine_path)
    ident = config.identify
    amplitude = ident.sine_share * truth["fc"]
    pre = contact.presliding(sine_path, ident.sine_frequency_hz, amplitude, inertia, Q)
    sine = _sine_stiffness(pre, config)
    assert not sine.determined
    slow, _ = ramp_and_twin(config, tmp_path)
    elements = config.observer.model.gms
    found = fit_gms_ramp(slow, Q, truth["fc"], truth["sigma2"], plant, elements, sine)
    assert found.converged and found.rms < config.period_s
    assert found.fs == pytest.approx(truth["fs"], rel=0.02)
    for name, value in (("vs", truth["vs"]), ("stiffness", 50.0)):
        lo, hi = found.interval[name]
        assert lo <= value <= hi, (name, lo, hi)
    assert found.stiffness >= sine.interval[0] / SINE_SLACK


# seed 2065's case 102 (4 096 counts): a small vs, Fs 1.8·Fc, its elements stiffer than the
# sine's lower bound; the sine's evidence as identify had it
CREEPING_TRUTH = {
    "fs": 0.59137,
    "fc": 0.32687,
    "vs": 0.0042958,
    "sigma2": 0.033955,
    "gms.stiffness": 38.599,
    "gms.attraction": 0.022027,
}
CREEPING_SINE = StiffnessEvidence(35.81, (25.244, 72.783), determined=False)


@pytest.mark.heavy
def test_a_contact_that_creeps_stuck_to_its_first_edges_is_found_with_the_stiffness_free(
    tmp_path: Path,
) -> None:
    """The ramp crosses its first two edges with every element stuck, at times the
    stiffness sets (1.8 % off it, 43 cycles off them at any vs): no fit from the grid at
    the sine's stiffnesses threads the edges (the best missed them by 36 cycles with vs
    5.6× the truth), so the grid runs again with the stiffness free, each point from a
    start that crosses the first edge on time: the ramp and its twin thread their edges,
    vs within 15 % and inside its interval."""
    truth = CREEPING_TRUTH
    sets = [f"sim.friction.{k}={v}" for k, v in truth.items()]
    config = load_config(None, ["sim.friction.kind=gms", *sets, f"encoder.counts_per_rev={COUNTS}"])
    plant = plant_parameters(config.plant)
    slow, fast = ramp_and_twin(config, tmp_path)
    elements = config.observer.model.gms
    fc, sigma2 = truth["fc"], truth["sigma2"]
    at_truth = dataclasses.replace(elements, attraction=truth["gms.attraction"])
    sim = BreakawaySimulator.of_ramp(slow, Q, fc, sigma2, plant, at_truth, 0.9, 12, 2, 2.0, True)
    contact = np.array([truth["fs"], truth["vs"], math.log10(truth["gms.stiffness"]), 0.0])
    contact[3] = sim.placed_start(contact)
    assert abs(sim.residual(contact)[0]) <= config.period_s
    found = fit_gms_ramp(slow, Q, fc, sigma2, plant, elements, CREEPING_SINE, companions=(fast,))
    assert found.converged and found.companions == 1
    assert found.vs == pytest.approx(truth["vs"], rel=0.15)
    lo, hi = found.interval["vs"]
    assert lo <= truth["vs"] <= hi


def test_a_ramp_s_stretch_runs_as_far_in_rad_as_twelve_counts_at_4096() -> None:
    assert [stretch_counts(2.0 * math.pi / n) for n in (1024, 4096, 65536)] == [12, 12, 192]


@pytest.mark.heavy
def test_a_fine_encoder_s_stretch_runs_past_the_presliding_to_the_breakaway(
    tmp_path: Path,
) -> None:
    """At 65 536 counts the stuck elements carry the load 40 counts before any slips:
    twelve counts' stretch saw only that, and its fits threaded the edges with Fs 17 %
    low and vs 5× the truth (seed 2065's case 99). The stretch as long in rad as at 4 096
    counts reaches the breakaway: Fs within 1 %, vs within 15 % and inside its interval."""
    counts = 65536
    truth = CREEPING_TRUTH
    sets = [f"sim.friction.{k}={v}" for k, v in truth.items()]
    config = load_config(None, ["sim.friction.kind=gms", *sets, f"encoder.counts_per_rev={counts}"])
    plant = plant_parameters(config.plant)
    q = 2.0 * math.pi / counts
    slow, fast = ramp_and_twin(config, tmp_path)
    sine = StiffnessEvidence(38.55, (37.37, 39.82), determined=True)  # identify's, there
    args = (slow, q, truth["fc"], truth["sigma2"], plant, config.observer.model.gms, sine)
    short = fit_gms_ramp(*args, travel_counts=12, companions=(fast,))
    assert short.converged and short.fs < 0.9 * truth["fs"]  # threaded, and wrong
    found = fit_gms_ramp(*args, companions=(fast,))
    assert found.converged
    assert found.fs == pytest.approx(truth["fs"], rel=0.01)
    assert found.vs == pytest.approx(truth["vs"], rel=0.15)
    lo, hi = found.interval["vs"]
    assert lo <= truth["vs"] <= hi


def _fitted_at_two(tmp_path: Path, truth: dict[str, Any]) -> tuple[RunConfig, BreakawayFit]:
    """A GMS truth's slow positive ramp fitted with its faster twin at δ 2, the paper's
    (its Fc and σ2 the truth's), as a coarse encoder's staircase leaves it."""
    config, sine, slow, fast = _contact(tmp_path, truth)
    found = fit_gms_ramp(
        slow,
        Q,
        truth["fc"],
        truth["sigma2"],
        plant_parameters(config.plant),
        config.observer.model.gms,
        sine,
        exponent=2.0,
        companions=(fast,),
    )
    return config, found


# δ 3.33 (seed 2056's 134th case): the staircase's slow levels stuck at 4 096 counts and
# left δ at the paper's 2, where the ramp's fit put vs 35 % high.
STEEPER: dict[str, Any] = {
    "kind": "gms",
    "fs": 0.44089,
    "fc": 0.40436,
    "vs": 0.011928,
    "sigma2": 0.0085855,
    "gms.stiffness": 48.442,
    "gms.attraction": 0.017856,
    "stribeck_exponent": 3.33308,
}


@pytest.mark.heavy
def test_a_gms_ramp_s_edges_free_the_curve_s_shape_where_they_reject_the_held_one(
    tmp_path: Path,
) -> None:
    """Fitted at δ 2, the ramp's edges are missed significantly worse than with δ free too:
    the fit takes the freed δ, near the truth's, its interval (no narrower than the scan's
    floor) holding it, and vs follows within 15 %."""
    _, found = _fitted_at_two(tmp_path, STEEPER)
    assert found.converged
    assert found.exponent == pytest.approx(STEEPER["stribeck_exponent"], rel=0.15)
    assert found.vs == pytest.approx(STEEPER["vs"], rel=0.15)
    for name in ("vs", SHAPE):
        lo, hi = found.interval[name]
        assert lo <= STEEPER[name] <= hi, (name, lo, hi)
    lo, hi = found.interval[SHAPE]
    assert lo <= found.exponent / SHAPE_MODEL_FACTOR
    assert hi >= min(found.exponent * SHAPE_MODEL_FACTOR, PLAUSIBLE_SHAPES[1])


# seed 2058's 107th case: a small vs on a steep curve, at 4 096 counts
STEEPEST: dict[str, Any] = {
    "kind": "gms",
    "fs": 0.34123,
    "fc": 0.17963,
    "vs": 0.0054254,
    "sigma2": 0.015852,
    "gms.stiffness": 23.689,
    "gms.attraction": 0.013926,
    "stribeck_exponent": 3.44339,
}


@pytest.mark.heavy
def test_a_gms_ramp_that_no_contact_at_the_held_delta_threads_has_delta_scanned(
    tmp_path: Path,
) -> None:
    """At δ 2 no contact threads the ramp's edges (missed by 4 cycles; vs was written 2.4×
    the truth, not determined): δ is scanned along the grid with the faster twin, and at
    the δ that threads both Fs is within 1 % and vs within 15 %, each interval, δ's (the
    scan's, no narrower than its floor) and the attraction's too, holding the truth's."""
    config, found = _fitted_at_two(tmp_path, STEEPEST)
    assert found.converged and found.rms < 2.0 * config.period_s
    assert found.exponent > 2.0 * SHAPE_MODEL_FACTOR  # off the δ held, past its floor
    assert found.fs == pytest.approx(STEEPEST["fs"], rel=0.01)
    assert found.vs == pytest.approx(STEEPEST["vs"], rel=0.15)
    assert (found.companions, found.contradicting) == (1, 0)  # the twin threaded with it
    for name in ("fs", "vs", SHAPE, "attraction"):
        lo, hi = found.interval[name]
        truth = STEEPEST["gms." + name if name == "attraction" else name]
        assert lo <= truth <= hi, (name, lo, hi)
    lo, hi = found.interval[SHAPE]
    assert lo <= found.exponent / SHAPE_MODEL_FACTOR
