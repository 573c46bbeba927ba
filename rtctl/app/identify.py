"""`rtctl identify`: the rig's friction model from experiments, run through the normal stack.

Each experiment (rtctl.app.identify_plan) is an ordinary run (`execute`: the same loop,
driver, supervisor, limits and MCAP recorder as `rtctl run`), one MCAP each, with the observer
off. The fits are rtctl.offline.identify_fit's (the static curve) and identify_contact's
(first motion, presliding), the choice between them rtctl.offline.identify_decide's; here
they are run in order and the result written as a config fragment with each value's interval
and how it was got. A fault mid-experiment is the
run's safe stop: the MCAP keeps its data, and identification stops naming the experiment.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import multiprocessing
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from rtctl.app import identify_attraction as attraction_fit
from rtctl.app import identify_bootstrap as bootstrap
from rtctl.app import identify_directions as directions
from rtctl.app.identify_evidence import (
    breakaway_evidence,
    breakaway_fits,
    ramps_shape,
    staircase_evidence,
)
from rtctl.app.identify_plan import (
    FAST,
    SLIDES,
    Experiment,
    companion,
    later_seconds,
    plan,
    presliding_experiment,
    slide_experiment,
)
from rtctl.app.identify_precision import (
    NOT_DETERMINED,
    NOT_IDENTIFIED,
    not_determined,
    uncertain,
)
from rtctl.app.identify_sensitivity import TRACKING_TARGET, Sensitivity, sensitivity
from rtctl.app.run import RunResult, execute
from rtctl.config import RunConfig
from rtctl.config.loading import config_digest
from rtctl.config.schema import to_plain
from rtctl.core.plant_model import plant_parameters
from rtctl.errors import ConfigError, RtctlError
from rtctl.offline import identify_contact as contact
from rtctl.offline import identify_fit as fit
from rtctl.offline.identify_breakaway import BreakawayFit
from rtctl.offline.identify_decide import (
    Decision,
    PathEvidence,
    choose_static_path,
    decide,
    hull,
    with_staircase_vs,
)
from rtctl.offline.identify_decide import resolved as resolved_level
from rtctl.offline.identify_fit import SHAPE
from rtctl.offline.identify_gms_ramp import StiffnessEvidence
from rtctl.offline.identify_slide import VS_RANGE, SlideFit

MODELS = ("stribeck", "lugre", "gms")
NO_INTERVAL = (math.nan, math.nan)


class IdentifyError(RtctlError):
    """An experiment stopped (a fault, a limit) or gave too little to fit."""


@dataclass
class Identified:
    model: str
    static: fit.StaticFit
    per_direction: dict[str, fit.StaticFit]
    breakaway: dict[str, float]
    presliding: contact.Presliding
    written: dict[str, Any]  # observer.model values as written
    notes: dict[str, str]  # per parameter: measured, or the documented choice and why
    experiments: list[dict[str, Any]] = field(default_factory=list)
    levels: list[fit.Level] = field(default_factory=list)
    damping_per_gain: float = 0.0
    rig_seconds: float = 0.0
    wall_seconds: float = 0.0
    decision: Decision | None = None  # which path, what each predicted, what was rejected
    # each direction's Fc and Fs, and those whose directions differ beyond their intervals
    # (then written both ways)
    sides: dict[str, directions.Side] = field(default_factory=dict)
    asymmetric: tuple[str, ...] = ()
    # the values known no better than identify is held to, and why (identify_precision)
    uncertain: dict[str, str] = field(default_factory=dict)
    # the contact's written values identified with a 95 % interval (LuGre's σ1, where the
    # breakaway edges chose the bristles' damping ratio)
    contact_interval: dict[str, tuple[float, float]] = field(default_factory=dict)
    # of the uncertain, those the experiments did not determine at all (identify_precision)
    undetermined: tuple[str, ...] = ()
    # how the observer's tracking turns on each value at its interval's ends
    # (identify_sensitivity); None where no observer is written or the check is off
    observer_check: Sensitivity | None = None

    def observer_named(self) -> tuple[str, ...]:
        """The values the observer check named: their intervals' ends let the observer track
        beyond its target (none where the check did not run)."""
        check = self.observer_check
        return tuple(check.beyond(self.model)) if check is not None else ()


def _run(exp: Experiment, folder: Path, say: Callable[[str], None]) -> tuple[Path, RunResult]:
    out = folder / f"{exp.name}.mcap"
    t0 = time.perf_counter()
    result = execute(exp.config, out)
    say(
        f"  {exp.name}: {result.simulated_s:.1f} s of rig time in "
        f"{time.perf_counter() - t0:.1f} s; {result.stats.stop_reason}; wrote {out}"
    )
    if result.stats.safe_stop or result.interrupted:
        raise IdentifyError(
            f"experiment {exp.name} stopped: {result.stats.stop_reason} (its data is in {out})"
        )
    return out, result


def ramp_and_twin(config: RunConfig, folder: Path) -> tuple[Path, Path]:
    """The plan's positive breakaway ramp and its faster twin, run on the simulated rig of
    `config` into `folder`, each as `identify` runs it: what the breakaway fit's tests and
    tools/bench_breakaway.py fit alone."""
    experiments = {e.name: e for e in plan(config)}
    paths = []
    for name in ("breakaway+", companion("breakaway+")):
        path = folder / f"{name.replace(' ', '-')}.mcap"
        execute(experiments[name].config, path)
        paths.append(path)
    return paths[0], paths[1]


@dataclass
class Observations:
    """What the staircase and the breakaway ramps gave, before any fit."""

    levels: list[fit.Level]
    breakaway: dict[str, float]  # each ramp's command at first motion
    slid_at: dict[str, float]  # ... and where its load slid (its peak)
    files: dict[str, Path]
    done: list[dict[str, Any]]
    rig_seconds: float  # run, not planned: a ramp ends once its load has slid


def _observe(
    config: RunConfig, experiments: list[Experiment], folder: Path, say: Callable[[str], None]
) -> Observations:
    q = 2.0 * math.pi / config.encoder.counts_per_rev
    ident = config.identify
    stair_path, ran = _run(experiments[0], folder, say)
    rig_seconds = ran.simulated_s
    stair = experiments[0].config.reference
    levels = fit.staircase_levels(stair_path, stair.levels, stair.dwell_s, ident.settle_s, q)
    done: list[dict[str, Any]] = [
        {"name": "staircase", "file": str(stair_path), "levels": len(levels)}
    ]
    breakaway: dict[str, float] = {}
    slid: dict[str, float] = {}
    files = {"staircase": stair_path}
    for exp in experiments[1:]:
        path, ran = _run(exp, folder, say)
        rig_seconds += ran.simulated_s
        files[exp.name] = path
        done.append({"name": exp.name, "file": str(path)})
        if exp.name.endswith(FAST):
            continue  # a faster twin: fitted with its direction's ramp, not tested alone
        breakaway[exp.name], slid[exp.name] = contact.ramp_motion(
            path, q, ident.breakaway_counts, ident.breakaway_travel
        )
    return Observations(levels, breakaway, slid, files, done, rig_seconds)


def _fs_spread(side: fit.StaticFit) -> float:
    lo, hi = side.interval["fs"]
    return (hi - lo) / abs(side.fs) if side.fs else math.inf


def _presliding(
    config: RunConfig,
    fc: float,
    obs: Observations,
    folder: Path,
    say: Callable[[str], None],
    inertia: float,
    q: float,
) -> tuple[contact.Presliding, RunResult]:
    """The presliding sine, at identify.sine_share of `fc`, run and read."""
    experiment = presliding_experiment(config, fc)
    path, ran = _run(experiment, folder, say)
    obs.done.append({"name": "presliding", "file": str(path)})
    ident = config.identify
    amplitude = ident.sine_share * fc
    return contact.presliding(path, ident.sine_frequency_hz, amplitude, inertia, q), ran


def _decided_static(
    obs: Observations,
    static: fit.StaticFit,
    decision: Decision,
    damping_per_gain: float,
    q: float,
) -> fit.StaticFit:
    """The static curve as written: the staircase's, or with the ramps' Fs held the rest
    refitted on the levels resolved on counts (and vs held too where those levels cannot
    determine it); Fs and vs with the decision's intervals, which carry the disagreement
    between paths. Fc and σ2 fitted with Fs (and vs) held are only as sure as what was held:
    they are refitted at the held values' interval ends, and their intervals span those."""
    if decision.path == "breakaway":
        held_levels = [lv for lv in obs.levels if resolved_level(lv, q)]
        shape, free = static.exponent, static

        def refit(fs: float, vs: float | None, exponent: float = shape) -> fit.StaticFit:
            try:
                return fit.fit_static(held_levels, damping_per_gain, fs, vs, exponent)
            except ValueError:  # under five levels resolved: Fc and σ2 alone, vs held too
                held_vs = decision.vs if vs is None else vs
                return fit.fit_static(held_levels, damping_per_gain, fs, held_vs, exponent)

        vs: float | None = None
        try:
            static = refit(decision.fs, None)
        except ValueError as exc:
            raise IdentifyError(
                f"the staircase resolved too few levels on counts to fit Fc and σ2 ({exc}); "
                "more levels (identify.levels) or a higher identify.v_max resolve more"
            ) from None
        if not all(math.isfinite(x) for n in ("fc", "sigma2") for x in static.interval[n]):
            # no level near vs: vs is not in the staircase, and leaving it free there
            # leaves the fit singular; with it held too, the fast levels pin Fc and σ2
            vs = decision.vs
            static = refit(decision.fs, vs)
        static = fit.widened(
            static,
            refit,
            decision.interval["fs"],
            None if vs is None else decision.interval["vs"],
            functools.partial(refit, decision.fs, vs),  # the fit as it is, δ held elsewhere
            fit.shape_ends(shape, free.interval.get(SHAPE)),
        )
        kept = {k: v for k, v in free.interval.items() if k == SHAPE}
        static = dataclasses.replace(
            static, vs=decision.vs, shape=free.shape, interval={**static.interval, **kept}
        )
    return dataclasses.replace(static, interval={**static.interval, **decision.interval})


def _shaped_by_ramps(
    obs: Observations,
    static: fit.StaticFit,
    ramps: dict[str, BreakawayFit],
    damping_per_gain: float,
    levels_rejected: bool = False,
) -> fit.StaticFit:
    """The static curve at the δ a ramp's scan chose (breakaway_fits' `scan`), where its
    interval is narrower than the staircase's (every plausible δ where the levels were too
    few to fit δ free), or where the two exclude each other: Fc, Fs, vs and σ2 refitted to
    the levels at that δ, held. The breakaway path is taken where the staircase did not
    resolve its slow levels, where δ shows; a staircase's free δ of 5.3, its interval
    [4.5, 6.1], had a truth of 1.1 (seed 2042 at 4 096 counts) that the ramps' edges chose.
    Where they contradict, the interval written spans both. Else the staircase's curve as
    it is. `levels_rejected`: the staircase's path was rejected by the ramps, and its δ with
    it (the shape of its Stribeck curve is where its Fs and vs went wrong), so the ramps'
    δ is taken whatever the intervals' widths."""
    scanned = ramps_shape(ramps)
    if scanned is None or (levels_rejected and scanned.exponent == static.exponent):
        return static
    ramps_lo, ramps_hi = scanned.interval[SHAPE]
    lo, hi = static.interval.get(SHAPE, fit.PLAUSIBLE_SHAPES)
    narrower = lo <= 0.0 or math.log(ramps_hi / ramps_lo) < math.log(hi / lo) or levels_rejected
    contradict = not (lo <= scanned.exponent <= hi or ramps_lo <= static.exponent <= ramps_hi)
    if not (narrower or contradict):
        return static
    held = fit.fit_static(obs.levels, damping_per_gain, exponent=scanned.exponent)
    if levels_rejected:
        levels = f"the staircase's δ {static.exponent:.3g} rejected with its path"
    elif SHAPE in static.interval:
        levels = f"the staircase's free δ {static.exponent:.3g}, 95 % [{lo:.3g}, {hi:.3g}]"
    else:
        levels = "too few levels slid to fit δ free"
    how = f"from the breakaway edges ({levels})"
    interval = (ramps_lo, ramps_hi)
    if contradict and not narrower:
        how += "; the staircase's and the ramps' δ contradict each other: the interval spans both"
        interval = (min(lo, ramps_lo), max(hi, ramps_hi))
    return dataclasses.replace(held, shape=how, interval={**held.interval, SHAPE: interval})


def _ramps_shaped(
    config: RunConfig,
    model: str,
    obs: Observations,
    curves: dict[str, fit.StaticFit],
    shapes: tuple[float, ...],
    static: fit.StaticFit,
    whole: dict[str, fit.StaticFit],
    damping_per_gain: float,
    sine: StiffnessEvidence | None,
) -> tuple[dict[str, BreakawayFit], fit.StaticFit, dict[str, fit.StaticFit]]:
    """The ramps fitted as the path whose Fs and vs they give (a LuGre contact's δ scanned on
    their edges), and the static curve and its directions at the δ they chose where that
    is the better known (_shaped_by_ramps)."""
    ramps = breakaway_fits(
        config,
        model,
        obs.files,
        obs.breakaway,
        curves,
        shapes,
        obs.slid_at,
        scan=model == "lugre",
        sine=sine,
    )
    shaped = _shaped_by_ramps(obs, static, ramps, damping_per_gain)
    if shaped is static:
        return ramps, static, whole
    return ramps, shaped, directions.per_direction(obs.levels, damping_per_gain, shaped.exponent)


def _ramps_fc(
    levels: list[fit.Level], damping_per_gain: float, q: float, static: fit.StaticFit
) -> dict[str, float]:
    """Each ramp's Fc to hold: its direction's where the directions' Fc intervals are
    disjoint (a ramp fitted with the pooled Fc would put the difference into its Fs, vs and
    δ); none where they agree. The pooled fit's own interval is no test: it is widened by
    the very difference, and on a contact of Fc+ 0.147 and Fc− 0.165 (each ±0.3 %) its
    width of 0.024 held both ramps at 0.155, and the positive ramp's scan took δ 4 for a
    curve of 2 (the observer then tracked 9.6× the exact one; seed 2058)."""
    side = directions.coulomb_sides(levels, damping_per_gain, q, static)
    if len(side) < 2 or not directions.disjoint(
        side["positive"].interval["fc"], side["negative"].interval["fc"]
    ):
        return {}
    return {ramp: side[name].fc for name, (ramp, _) in directions.DIRECTIONS.items()}


def _write_directions(
    static: fit.StaticFit,
    found: dict[str, directions.Side],
    differ: tuple[str, ...],
    written: dict[str, Any],
    notes: dict[str, str],
) -> fit.StaticFit:
    """Where the directions differ beyond their intervals, both are written: fc and fs the
    positive's (the static fit as reported carries them), fc_negative and fs_negative the
    negative's, each with its interval and how it was got."""
    if not differ:
        return static
    pos, neg = found["positive"], found["negative"]
    said = ", ".join(differ)
    for name in directions.COMPARED:
        lo, hi = neg.interval[name]
        written[name] = getattr(pos, name)
        written[f"{name}_negative"] = getattr(neg, name)
        notes[f"{name}_negative"] = (
            f"[{lo:.6g}, {hi:.6g}] ({neg.how[name]}; the directions' {said} differ beyond "
            "their 95 % intervals)"
        )
        notes[name] = f"{pos.how[name]} ({notes[name]})"
    written["fs"] = max(written["fs"], written["fc"])
    written["fs_negative"] = max(written["fs_negative"], written["fc_negative"])
    interval = {**static.interval, "fc": pos.interval["fc"], "fs": pos.interval["fs"]}
    return dataclasses.replace(static, fc=pos.fc, fs=pos.fs, interval=interval)


def _contact(
    model: str, pre: contact.Presliding, config: RunConfig, inertia: float
) -> dict[str, Any]:
    """The contact as the presliding sine found it (measured, or the softest the data allow
    where it stayed inside a count; the damping chosen), as observer.model values: what the
    fragment writes unless the ramps' stiffness replaces it (_stiffness_from_ramps)."""
    stiffness = contact.choose_stiffness(pre)[0]
    per_element = stiffness / config.observer.model.gms.elements
    if model == "gms":
        gms = {**to_plain(config.observer.model.gms), "stiffness": per_element}
        return {"gms": gms | {"fractions": None}}
    if model == "lugre":
        return {"sigma0": stiffness, "sigma1": contact.lugre_damping(stiffness, inertia)}
    return {}


def _stiffness_from_ramps(
    model: str,
    pre: contact.Presliding,
    ramps: dict[str, BreakawayFit],
    inertia: float,
    written: dict[str, Any],
    notes: dict[str, str],
) -> None:
    """Where the presliding sine did not determine the stiffness (under three counts), the
    breakaway trajectories' contact stiffness is written (the sine bounds it from below). A
    GMS contact's ramps always: their fit searched the stiffness inside what the sine and the
    ramp's own climb allow (identify_gms_ramp), which reads soft contacts the sine reads
    low."""
    gms_ramps = model == "gms" and all(r.converged for r in ramps.values())
    if not ramps or (pre.determined and not gms_ramps):
        return
    stiffness = float(np.mean([r.stiffness for r in ramps.values()]))
    lo = min(r.interval["stiffness"][0] for r in ramps.values())
    hi = max(r.interval["stiffness"][1] for r in ramps.values())
    sine = (
        f"the presliding sine's {contact.choose_stiffness(pre)[0]:.4g} "
        f"(95 % [{pre.interval[0]:.4g}, {pre.interval[1]:.4g}]) bounding the search"
        if pre.determined
        else f"the presliding sine moved {pre.counts_peak_to_peak} count(s) (it bounds the "
        f"stiffness from below, at {pre.interval[0]:.4g})"
    )
    if model == "gms":
        sine += "; the sine's is the elements' total"
    inside = f"from the breakaway trajectories, simulated, 95 % [{lo:.4g}, {hi:.4g}]: {sine}"
    if model == "lugre":
        written["sigma0"] = stiffness
        written["sigma1"] = contact.lugre_damping(stiffness, inertia)
        notes["sigma0"] = inside
    elif model == "gms":
        written["gms"] = {**written["gms"], "stiffness": stiffness}
        notes["gms.stiffness"] = inside + " (each element's)"


def _damping_from_ramps(
    model: str,
    ramps: dict[str, BreakawayFit],
    inertia: float,
    written: dict[str, Any],
    notes: dict[str, str],
) -> tuple[float, float] | None:
    """LuGre's σ1 as the breakaway edges saw it: each ramp's fit's damping ratio (its fit
    follows the ratio's profile: identify_breakaway._damping_profile) at its stiffness,
    the ramps' mean; its interval from the ratios the edges allow at the stiffnesses they
    allow, or None where no ramp was fitted.
    An observer with σ1 at a ratio of 0.25 on bristles of 0.93 tracked 3.7× worse than the
    exact one, 0.7× with the true σ1 (a development draw's truth at 4 096 counts)."""
    if model != "lugre" or not ramps:
        return None
    sigma1 = [contact.lugre_damping(r.stiffness, inertia, r.damping_ratio) for r in ramps.values()]
    written["sigma1"] = float(np.mean(sigma1))
    zeta = float(np.mean([r.damping_ratio for r in ramps.values()]))
    lo = min(r.interval["damping_ratio"][0] for r in ramps.values())
    hi = max(r.interval["damping_ratio"][1] for r in ramps.values())
    soft = min(r.interval["stiffness"][0] for r in ramps.values())
    stiff = max(r.interval["stiffness"][1] for r in ramps.values())
    interval = (
        min(contact.lugre_damping(soft, inertia, lo), written["sigma1"]),
        max(contact.lugre_damping(stiff, inertia, hi), written["sigma1"]),
    )
    passive = contact.lugre_passive(
        written["sigma1"], written["sigma2"], written["fs"], written["fc"]
    )
    notes["sigma1"] = (
        f"[{interval[0]:.4g}, {interval[1]:.4g}]: the bristle damping ratio the breakaway "
        f"trajectories chose, {zeta:.2g} (95 % [{lo:.2g}, {hi:.2g}]), at their stiffness "
        f"(95 % [{soft:.4g}, {stiff:.4g}]) and the plant's inertia; the usual passivity "
        "condition "
        f"{'holds' if passive else 'does not hold'}"
    )
    return interval


def _sine_stiffness(pre: contact.Presliding, config: RunConfig) -> StiffnessEvidence:
    """What the presliding sine says of each GMS element's stiffness (the sine sees the N
    equal elements' total)."""
    elements = config.observer.model.gms.elements
    lo, hi = pre.interval
    per_element = (lo / elements, hi / elements)
    return StiffnessEvidence(pre.stiffness / elements, per_element, pre.determined)


def _attraction_from_ramps(
    model: str, ramps: dict[str, BreakawayFit], written: dict[str, Any], notes: dict[str, str]
) -> tuple[float, float] | None:
    """A GMS contact's attraction as its ramps' edges chose it (identify_gms_ramp): their
    geometric mean, the interval spanning theirs; None where no ramp fitted it."""
    chosen = [r for r in ramps.values() if math.isfinite(r.attraction)] if model == "gms" else []
    if not chosen:
        return None
    attraction = float(np.exp(np.mean([math.log(r.attraction) for r in chosen])))
    interval = hull(*(r.interval["attraction"] for r in chosen))
    written["gms"] = {**written["gms"], "attraction": attraction}
    twinned = sum(1 for r in chosen if r.companions)
    notes["gms.attraction"] = (
        f"[{interval[0]:.4g}, {interval[1]:.4g}]: from the breakaway trajectories, simulated "
        f"from the recording's start ({len(chosen)} ramp(s), {twinned} with its faster twin)"
    )
    contradicted = [name for name, r in ramps.items() if r.contradicting]
    if contradicted:
        notes["gms.attraction"] += (
            f"; {', '.join(contradicted)}: the faster twin's edges and the ramp's are not "
            "threaded by one contact (the experiments contradict each other), the ramp "
            "fitted alone"
        )
    return interval


def _slide(
    config: RunConfig,
    model: str,
    static: fit.StaticFit,
    written: dict[str, Any],
    notes: dict[str, str],
    obs: Observations,
    folder: Path,
    say: Callable[[str], None],
) -> tuple[fit.StaticFit, tuple[float, float] | None, float]:
    """A GMS contact's attraction from the sliding sine, where the encoder resolves it
    (identify_plan.slide_experiment), written over the ramps' (which trade it against vs);
    vs too where the sine's interval is narrower than the written one's. The static curve,
    the attraction's interval (None where the sine did not run) and the sine's rig time."""
    experiment = slide_experiment(config, static.vs) if model == "gms" else None
    if experiment is None:
        return static, None, 0.0
    path, ran = _run(experiment, folder, say)
    obs.done.append({"name": experiment.name, "file": str(path)})
    written_interval = static.interval.get("vs")
    vs_interval = written_interval if attraction_fit.bounded(written_interval) else VS_RANGE
    slide = attraction_fit.fit_sliding(experiment, path, written, vs_interval)
    experiment, slide, again_s = _slide_again(config, experiment, slide, written, obs, folder, say)
    seconds = ran.simulated_s + again_s
    lo, hi = slide.interval["attraction"]
    written["gms"] = {**written["gms"], "attraction": slide.attraction}
    notes["gms.attraction"] = (
        f"[{lo:.4g}, {hi:.4g}]: from the sliding sine's command, the rig as identified "
        f"simulated under it ({slide.simulations} attractions and vs)"
    )
    if "attraction" in slide.on_edge:
        notes["gms.attraction"] += "; at the edge of the range searched"
    swept = attraction_fit.resolved(slide, attraction_fit.slowest(experiment))
    # the sine's vs where it is the sharper, or where the two contradict each other and the
    # sine swept the Stribeck curve about its own (resolved, not at its search's edge)
    contradicts = (
        attraction_fit.apart(slide, written_interval) and swept and "vs" not in slide.on_edge
    )
    if attraction_fit.sharper(slide, written_interval) or contradicts:
        lo, hi = slide.interval["vs"]
        interval = {**static.interval, "vs": slide.interval["vs"]}
        static = dataclasses.replace(static, vs=slide.vs, interval=interval)
        written["vs"] = slide.vs
        if contradicts and written_interval is not None:
            was_lo, was_hi = written_interval
            why = f"its interval apart from [{was_lo:.4g}, {was_hi:.4g}], that of the value"
        else:
            why = "narrower than the interval of the value"
        notes["vs"] = f"from the sliding sine's command, [{lo:.4g}, {hi:.4g}] ({why} {notes['vs']})"
        if not swept:
            notes["vs"] += "; below the sine's slowest speed, which resolves no smaller vs"
        if experiment.name != "sliding":
            notes["vs"] += f"; the {experiment.name} sine's, each about the last one's vs"
    return static, slide.interval["attraction"], seconds


def _slide_again(
    config: RunConfig,
    experiment: Experiment,
    slide: SlideFit,
    written: dict[str, Any],
    obs: Observations,
    folder: Path,
    say: Callable[[str], None],
) -> tuple[Experiment, SlideFit, float]:
    """A sine centred far above the vs it fitted, or whose best vs sat at the edge of what
    it searched (the ramps' vs and its interval several times the truth's), ran where the
    Stribeck curve had fallen away: it is run again about that vs, searched from the range's
    low end to the last interval's high end, from its attraction, up to SLIDES sines in all.
    The last sine and its fit, and the rig time of those run here."""
    seconds = 0.0
    for count in range(2, SLIDES + 1):
        slowest = attraction_fit.slowest(experiment)
        if attraction_fit.resolved(slide, slowest) and "vs" not in slide.on_edge:
            break  # resolved: no sine again
        again = slide_experiment(config, slide.vs)
        if again is None or attraction_fit.slowest(again) >= slowest:
            break  # none to run about that vs, or none slower
        experiment = dataclasses.replace(again, name=f"{again.name}-{count}")
        path, ran = _run(experiment, folder, say)
        obs.done.append({"name": experiment.name, "file": str(path)})
        start = {**written, "gms": {**written["gms"], "attraction": slide.attraction}}
        below = (VS_RANGE[0], slide.interval["vs"][1])
        slide = attraction_fit.fit_sliding(experiment, path, start, below)
        seconds += ran.simulated_s
    return experiment, slide, seconds


def written_value(written: dict[str, Any], name: str) -> float:
    """A written value by its dotted name (gms.attraction: written["gms"]["attraction"])."""
    value: Any = written
    for part in name.split("."):
        value = value[part]
    return float(value)


def identify(
    config: RunConfig, model: str, folder: Path, say: Callable[[str], None] = print
) -> Identified:
    if model not in MODELS:
        raise ConfigError("--model", " | ".join(MODELS), model)
    experiments = plan(config)
    total = sum(e.seconds for e in experiments) + later_seconds(config)
    # the sliding sine is planned once vs is known, and runs only where the encoder resolves it
    and_sliding = " (and a sliding sine where the encoder resolves it)" if model == "gms" else ""
    say(
        f"rtctl identify: {len(experiments) + 1} experiments{and_sliding}, at most {total:.0f} s "
        f"of rig time ({config.clock}); MCAPs in {folder}"
    )
    folder.mkdir(parents=True, exist_ok=True)
    wall0 = time.perf_counter()
    q = 2.0 * math.pi / config.encoder.counts_per_rev
    plant = plant_parameters(config.plant)
    damping_per_gain = plant.damping / plant.input_gain
    inertia = plant.inertia / plant.input_gain  # in command units per rad/s²
    obs = _observe(config, experiments, folder, say)
    static = fit.fit_static(obs.levels, damping_per_gain, shape=True)
    sliding = fit.sliding(obs.levels, damping_per_gain)
    whole = directions.per_direction(obs.levels, damping_per_gain, static.exponent)
    split = directions.staircase_split(whole)
    # where the directions are split, the pooled curve is no one's: the staircase pins Fs
    # down as well as its less sure direction does
    basis = max(whole.values(), key=_fs_spread) if split else static
    preferred = choose_static_path(sliding, basis, obs.breakaway, q)
    fc_of = {} if split else _ramps_fc(obs.levels, damping_per_gain, q, static)
    # the presliding sine inside the softest side's Coulomb level
    softest = min([static.fc, *(w.fc for w in whole.values())])
    pre, ran = _presliding(config, softest, obs, folder, say, inertia, q)
    curves = directions.ramp_curves(static, whole, fc_of, split)
    sine = _sine_stiffness(pre, config) if model == "gms" else None
    shapes = fit.shape_ends(static.exponent, static.interval.get(SHAPE))
    # where the staircase is the path preferred, its intervals widened by its own bias before
    # they are tested on the ramps: the rig as fitted (the contact as the sine found it)
    # simulated under the staircase in a worker process while the ramps are fitted here;
    # where it is not preferred, it resolved too little for a bias to mean much
    stair_bias: dict[str, float] = {}
    if preferred.path == "staircase":
        sine_contact = _contact(model, pre, config, inertia)
        boot = bootstrap.planned(config, static, whole, split, sine_contact)
        spawn = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(max_workers=1, mp_context=spawn) as worker:
            simulated = worker.submit(bootstrap.simulated_levels, config, model, boot.rig)
            ramps = breakaway_fits(
                config, model, obs.files, obs.breakaway, curves, shapes, obs.slid_at, sine=sine
            )
            levels = simulated.result()
        static, whole, stair_bias = bootstrap.widen_staircase(
            static, whole, boot, levels, damping_per_gain
        )
    else:
        ramps, static, whole = _ramps_shaped(
            config, model, obs, curves, shapes, static, whole, damping_per_gain, sine
        )
    curve_of = directions.ramp_curves(static, whole, fc_of, split)  # widened intervals
    moved, slid = obs.breakaway, obs.slid_at
    paths = {
        "staircase": staircase_evidence(
            config, model, obs.files, static, ramps, curve_of, moved, slid
        )
    }

    def ramps_evidence(
        static: fit.StaticFit,
        whole: dict[str, fit.StaticFit],
        ramps: dict[str, BreakawayFit],
    ) -> PathEvidence:
        curve_of = directions.ramp_curves(static, whole, fc_of, split) if split else None
        return breakaway_evidence(
            config, static, sliding, damping_per_gain, ramps, curve_of, moved, slid
        )

    if ramps:
        paths["breakaway"] = ramps_evidence(static, whole, ramps)
    decision = decide(preferred, paths)
    staircase_rejected = paths["staircase"].verdict() is not None
    if (
        model == "lugre"
        and preferred.path == "staircase"
        and decision.path == "breakaway"
        and staircase_rejected
    ):
        # The ramps were fitted at the staircase's δ, the path preferred; the evidence
        # rejected that path, and its δ with it (where the staircase stands and the ramps
        # are written for their sharper Fs, its δ stands too: scanned again, the twelve rigs
        # of seed 2052 the rule's first form wrote so came out the same, up to 5 s slower).
        # The ramps' path written is fitted again with δ scanned on their edges, as where it
        # is preferred: on a contact of δ 0.55 whose staircase tail took a δ-2 curve with vs
        # wide, the ramps fitted at 2 wrote vs 59 % low and Fs 3.6 % low outside its interval.
        ramps, static, whole = _ramps_shaped(
            config, model, obs, curves, shapes, static, whole, damping_per_gain, sine
        )
        paths["breakaway"] = ramps_evidence(static, whole, ramps)
        decision = decide(preferred, paths)
    if model == "lugre" and decision.path == "breakaway" and staircase_rejected:
        # The staircase rejected, a δ it chose is not kept for its narrower interval: on a
        # paper's contact (δ 2, σ0 379) at 4 096 counts a rejected staircase with Fs 19 %
        # low fitted δ 3.97 [3.18, 4.96], which the ramps' edges did not rule out; written,
        # the observer tracked 16× the exact one's mse, with δ 2 1.3× (seed 2054).
        shaped = _shaped_by_ramps(obs, static, ramps, damping_per_gain, levels_rejected=True)
        if shaped is not static:
            static = shaped
            whole = directions.per_direction(obs.levels, damping_per_gain, static.exponent)
            paths["breakaway"] = ramps_evidence(static, whole, ramps)
            decision = decide(preferred, paths)
    stair_vs = decision.vs
    decision = with_staircase_vs(decision, obs.levels, damping_per_gain, static.exponent)
    if decision.path == "staircase" and split:
        static = directions.combined(static, whole)
    static = _decided_static(obs, static, decision, damping_per_gain, q)
    breakaway_rejected = "breakaway" in paths and paths["breakaway"].verdict() is not None
    found = directions.sides(
        obs.levels,
        damping_per_gain,
        q,
        decision,
        ramps,
        static.exponent,
        whole,
        static.fs,
        ramps_rejected=breakaway_rejected,
    )
    if not decision.determined:
        found = directions.undetermined(found, decision.interval["fs"])
    differ = directions.differing(found)
    written, notes = _written(config, model, static, pre, inertia, q)
    how = (
        "fitted to the staircase"
        if decision.path == "staircase"
        else f"from the breakaway trajectories, simulated ({preferred.reason})"
    )
    if not decision.determined:
        how = f"{NOT_DETERMINED} (the experiments contradict each other); written: {how}"
    notes["fs"] = notes["vs"] = how
    if decision.vs_path:
        held = "'s levels with the ramps' Fs held" if decision.vs != stair_vs else ""
        notes["vs"] = f"fitted to the staircase{held} (both paths stand, its vs interval narrower)"
    if decision.path == "staircase":
        for name, bias in stair_bias.items():
            if name in notes:
                notes[name] += f"; interval widened by the staircase's bias at its fit, {bias:+.3g}"
    _stiffness_from_ramps(model, pre, ramps, inertia, written, notes)
    damping = _damping_from_ramps(model, ramps, inertia, written, notes)
    attraction = _attraction_from_ramps(model, ramps, written, notes)
    static = _write_directions(static, found, differ, written, notes)
    static, slide_interval, slide_s = _slide(
        config, model, static, written, notes, obs, folder, say
    )
    static = with_shape_interval(static)
    contact_interval = {} if damping is None else {"sigma1": damping}
    attraction = slide_interval or attraction
    if attraction is not None:
        contact_interval["gms.attraction"] = attraction
    values, intervals = intervals_written(static, found, differ, written, contact_interval)
    named = uncertain(values, intervals, notes)
    undetermined = not_determined(values, intervals, notes)
    checked = _observer_check(config, model, written, intervals, named, say)
    return Identified(
        model,
        static,
        whole,
        obs.breakaway,
        pre,
        written,
        notes,
        obs.done,
        obs.levels,
        damping_per_gain,
        obs.rig_seconds + ran.simulated_s + slide_s,
        time.perf_counter() - wall0,
        decision,
        found,
        differ,
        named,
        contact_interval,
        undetermined,
        checked,
    )


def _observer_check(
    config: RunConfig,
    model: str,
    written: dict[str, Any],
    intervals: dict[str, tuple[float, float]],
    named: dict[str, str],
    say: Callable[[str], None],
) -> Sensitivity | None:
    """The observer check (identify_sensitivity), where an observer is written and
    identify.observer_seeds asks for it: each value whose interval lets the observer track
    beyond its target is named in `named`, with the ratio and the end."""
    seeds = config.identify.observer_seeds
    if model not in TRACKING_TARGET or seeds == 0:
        return None
    t0 = time.perf_counter()
    checked = sensitivity(config, model, written, intervals, seeds)
    for name, ratio in checked.beyond(model).items():
        why = (
            f"the observer tracks {ratio:.1f}x worse with it at {checked.at[name]:.4g}, an "
            "end of its 95 % interval (the rig as identified, simulated)"
        )
        named[name] = f"{named[name]}; {why}" if name in named else why
    say(
        f"  observer check: {len(checked.ratio)} values at their intervals' ends, "
        f"{time.perf_counter() - t0:.1f} s"
    )
    return checked


def with_shape_interval(static: fit.StaticFit) -> fit.StaticFit:
    """The static curve with δ's interval: the free fit's, or where too few levels slid to
    fit δ free, every plausible one (identify_fit.PLAUSIBLE_SHAPES), not the point δ was
    held at: the levels did not determine it."""
    if SHAPE in static.interval:
        return static
    return dataclasses.replace(static, interval={**static.interval, SHAPE: fit.PLAUSIBLE_SHAPES})


def intervals_written(
    static: fit.StaticFit,
    found: dict[str, directions.Side],
    differ: tuple[str, ...],
    written: dict[str, Any],
    contact_interval: dict[str, tuple[float, float]],
) -> tuple[dict[str, float], dict[str, tuple[float, float]]]:
    """Each written value with a 95 % interval, by its dotted name, and the intervals: the
    static curve's (δ where it was fitted), the contact's, and the negative side's where
    the directions were written apart."""
    values = {name: float(getattr(static, name)) for name in fit.NAMES}
    intervals = {name: static.interval[name] for name in fit.NAMES}
    for name, interval in contact_interval.items():
        values[name], intervals[name] = written_value(written, name), interval
    if SHAPE in static.interval:
        values[SHAPE], intervals[SHAPE] = static.exponent, static.interval[SHAPE]
    if differ:
        negative = found["negative"]
        for name in directions.COMPARED:
            values[f"{name}_negative"] = float(getattr(negative, name))
            intervals[f"{name}_negative"] = negative.interval[name]
    return values, intervals


def _written(
    config: RunConfig,
    model: str,
    static: fit.StaticFit,
    pre: contact.Presliding,
    inertia: float,
    q: float,
) -> tuple[dict[str, Any], dict[str, str]]:
    written: dict[str, Any] = dict(to_plain(config.observer.model))
    written.update(
        {"fc": static.fc, "fs": max(static.fs, static.fc), "vs": static.vs, "sigma2": static.sigma2}
    )
    written[SHAPE] = static.exponent
    notes = {k: "fitted to the staircase" for k in ("fc", "fs", "vs", "sigma2")}
    if SHAPE in static.interval:
        lo, hi = static.interval[SHAPE]
        notes[SHAPE] = f"{static.shape}; 95 % [{lo:.3g}, {hi:.3g}]"
    else:
        lo, hi = fit.PLAUSIBLE_SHAPES
        notes[SHAPE] = (
            f"{static.shape}; not determined: too few levels slid to fit δ free, so any "
            f"plausible one [{lo:g}, {hi:g}] (the interval written)"
        )
    why = contact.choose_stiffness(pre)[1]
    written.update(_contact(model, pre, config, inertia))
    if model == "lugre":
        notes["sigma0"] = why
        passive = contact.lugre_passive(written["sigma1"], static.sigma2, static.fs, static.fc)
        notes["sigma1"] = (
            "chosen, not fitted: bristle damping ratio 0.25 at the written σ0 and the plant's "
            f"inertia; the usual passivity condition {'holds' if passive else 'does not hold'}"
        )
    elif model == "gms":
        elements = written["gms"]["elements"]
        notes["gms.stiffness"] = f"{why} (the total shared by {elements} equal elements)"
        # the attraction from the ramps where they fit it (_attraction_from_ramps)
        notes["gms.attraction"] = notes["gms.damping"] = NOT_IDENTIFIED
    return written, notes


def fragment(config: RunConfig, result: Identified) -> str:
    """The YAML config fragment: observer.kind and observer.model as identified, each value's
    interval and how it was got in comments."""
    observer_kind = "none" if result.model == "stribeck" else result.model
    body = yaml.safe_dump(
        {"observer": {"kind": observer_kind, "model": result.written}}, sort_keys=False
    )
    s = result.static
    lines = [
        f"# rtctl identify --model {result.model}: {time.strftime('%Y-%m-%d %H:%M:%S')}",
        f"# rig config sha256 {config_digest(config)[:12]}; "
        f"{result.rig_seconds:.0f} s of experiments",
        "# 95 % intervals and how each value was got:",
    ]
    for name in fit.NAMES:
        lo, hi = s.interval[name]
        lines.append(f"#   {name}: [{lo:.6g}, {hi:.6g}] ({result.notes[name]})")
    lo, hi = result.presliding.interval
    lines.append(
        f"#   presliding stiffness: [{lo:.6g}, {hi:.6g}] "
        f"({result.presliding.counts_peak_to_peak} counts peak to peak)"
    )
    for name, note in result.notes.items():
        if name not in fit.NAMES:
            lines.append(f"#   {name}: {note}")
    lines.append(f"# hold-out rms of the static curve: {s.holdout_rms:.3g} (command units)")
    if result.observer_check is not None and result.observer_check.ratio:
        ratios = sorted(result.observer_check.ratio.items(), key=lambda kv: -kv[1])
        lines.append(
            "# observer check, its mse with one value at an end of its 95 % interval over "
            "the written model's: " + ", ".join(f"{n} {r:.2f}x" for n, r in ratios)
        )
    if result.uncertain:
        lines.append("# UNCERTAIN (the observer may track worse than with the exact model):")
        lines.extend(f"#   {name}: {why}" for name, why in result.uncertain.items())
    if result.decision is not None:
        lines.append(f"# Fs and vs: the {result.decision.path} path; the evidence:")
        lines.extend(f"#   {finding}" for finding in result.decision.findings)
    if result.model == "stribeck":
        lines.append("# a static model: written for reference; no dynamic observer uses it")
    return "\n".join(lines) + "\n" + body
