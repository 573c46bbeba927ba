"""`rtctl identify` over many truths: draw simulated rigs' friction from stated ranges with a
seed, identify each at a resolution, and score the result against the truth — each value's
error, whether its 95 % interval holds the truth, and the observer built from it tracking
against the one with the exact model. tools/validate_identify.py runs it at scale; the tests
run a small draw on another seed.

The ranges are the plausible rig's (the paper's values sit inside them): Fs 0.15–0.6, Fc/Fs
0.5–0.95, vs 0.004–0.04, σ0 300–5 000, σ1 from a bristle damping ratio 0.1–1 at the plant's
inertia, σ2 0.005–0.05; a GMS contact's element stiffness 10–100 and attraction 0.01–0.05.
Scales that span a decade are drawn log-uniform. A real contact is not the paper's curve, so
of every three truths one is (the paper's Gaussian Stribeck curve, the same both ways), one
differs by direction (Fc− and Fs− each 0.8–1.2 times the positive side's, Fc− ≤ Fs−), and one
has another Stribeck exponent δ (0.5–4, log-uniform; identify fits δ where the staircase
shows the paper's δ = 2 does not fit, and δ is scored too). LuGre's σ1, which identify
writes from the bristles’ damping ratio the breakaway edges chose, is scored within ±100 %.
"""

from __future__ import annotations

import copy
import math
import statistics
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from rtctl.app.identify import Identified, identify, written_value
from rtctl.app.identify_precision import PRECISION
from rtctl.app.identify_sensitivity import (
    TRACKING_TARGET,
    model_value,
    observer_sets,
    set_value,
)
from rtctl.app.run import execute
from rtctl.config import load_config
from rtctl.offline.identify_fit import SHAPE

STATIC = ("fc", "fs", "vs", "sigma2")
NEGATIVE = ("fc_negative", "fs_negative")  # scored where the truth differs by direction
# scored where identify wrote it with an interval (LuGre's σ1, a GMS contact's attraction)
CONTACT = ("sigma1", "gms.attraction")
SCORED = (*STATIC, *NEGATIVE, SHAPE, *CONTACT)
# Within these of the truth a value is right (vs 15 %, the others 3 %: the precision identify
# is held to, and names a value uncertain beyond); at 1 024 counts twice these, or flagged not
# determined.
TOLERANCE = {**PRECISION, SHAPE: 0.15}
COARSE_COUNTS = 1024
PAPERS_SHAPE = 2.0  # a truth drawn without δ has the paper's


@dataclass(frozen=True)
class Sensing:
    counts: int
    estimator: str  # encoder.velocity_source

    @property
    def name(self) -> str:
        return f"{self.counts} {self.estimator}"

    @classmethod
    def parse(cls, text: str) -> Sensing:
        """`COUNTS[:ESTIMATOR]` as the tools take it (the estimator `model` where left out)."""
        counts, _, estimator = text.partition(":")
        return cls(int(counts), estimator or "model")


def _log_uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


def draw_truths(seed: int, lugre: int, gms: int, inertia: float = 0.63) -> list[dict[str, Any]]:
    """`lugre` LuGre truths and `gms` GMS ones, as `sim.friction` values with their kind."""
    rng = np.random.default_rng(seed)
    truths = []
    for i in range(lugre + gms):
        fs = float(rng.uniform(0.15, 0.6))
        sigma0 = _log_uniform(rng, 300.0, 5000.0)
        zeta = _log_uniform(rng, 0.1, 1.0)
        truth: dict[str, Any] = {
            "kind": "lugre" if i < lugre else "gms",
            "fs": fs,
            "fc": fs * float(rng.uniform(0.5, 0.95)),
            "vs": _log_uniform(rng, 0.004, 0.04),
            "sigma0": sigma0,
            "sigma1": 2.0 * zeta * math.sqrt(sigma0 * inertia),
            "sigma2": _log_uniform(rng, 0.005, 0.05),
        }
        if truth["kind"] == "gms":
            truth["gms.stiffness"] = _log_uniform(rng, 10.0, 100.0)
            truth["gms.attraction"] = _log_uniform(rng, 0.01, 0.05)
        if i % 3 == 1:  # differs by direction
            truth["fc_negative"] = truth["fc"] * float(rng.uniform(0.8, 1.2))
            fs_negative = truth["fs"] * float(rng.uniform(0.8, 1.2))
            truth["fs_negative"] = max(fs_negative, truth["fc_negative"] / 0.95)
        elif i % 3 == 2:  # another shape
            truth[SHAPE] = _log_uniform(rng, 0.5, 4.0)
        truths.append(truth)
    return truths


@dataclass
class Case:
    """One truth identified at one sensing, and how it came out."""

    truth: dict[str, Any]
    sensing: str
    counts: int
    estimate: dict[str, float] = field(default_factory=dict)
    interval: dict[str, tuple[float, float]] = field(default_factory=dict)
    determined: bool = True
    asymmetric: tuple[str, ...] = ()  # written apart by direction (identify's finding)
    path: str = ""  # the path identify wrote Fs and vs from
    uncertain: tuple[str, ...] = ()  # the values identify named uncertain
    undetermined: tuple[str, ...] = ()  # of them, those it said were not determined
    # of them, those whose interval's ends let the observer track beyond its target on the
    # rig as identified (the observer check, identify_sensitivity)
    observer_named: tuple[str, ...] = ()
    tracking_ratio: float = math.nan  # identified observer's true mse / the exact one's
    wall_s: float = math.nan
    error: str = ""  # identification refused or failed: why

    def relative_error(self, name: str) -> float:
        return self.estimate[name] / float(self.truth[name]) - 1.0

    def within(self, name: str) -> bool:
        """Right within the tolerance (at 1 024 counts twice it, or the value said not
        determined: the report's `undetermined`, which takes in Fs and vs where the
        experiments contradict each other)."""
        return self.within_tolerance(name) or (self.counts <= COARSE_COUNTS and self.flagged(name))

    def within_tolerance(self, name: str) -> bool:
        """Right within the tolerance (twice it at 1 024 counts), flagged or not."""
        tol = TOLERANCE[name] * (2.0 if self.counts <= COARSE_COUNTS else 1.0)
        return abs(self.relative_error(name)) <= tol

    def flagged(self, name: str) -> bool:
        """Said not determined by the report: the value, or for a negative side identify
        did not write apart, the pooled value it was scored as (_score)."""
        side = name.removesuffix("_negative")
        return (name if side in self.asymmetric else side) in self.undetermined

    def covered(self, name: str) -> bool:
        lo, hi = self.interval[name]
        return bool(lo <= float(self.truth[name]) <= hi)

    def narrow_miss(self, name: str) -> bool:
        """An interval narrower than ±5 % that misses the truth by more than its width."""
        lo, hi = self.interval[name]
        half, mid = (hi - lo) / 2.0, (hi + lo) / 2.0
        if not (math.isfinite(half) and half < 0.05 * abs(mid)) or self.covered(name):
            return False
        miss = min(abs(float(self.truth[name]) - lo), abs(float(self.truth[name]) - hi))
        return miss > 2.0 * half


def truth_sets(truth: dict[str, Any]) -> list[str]:
    """A drawn truth as `--set` overrides of the simulated rig's friction."""
    return [f"sim.friction.{k}={v}" for k, v in truth.items()]


def rig_sets(truth: dict[str, Any], sensing: Sensing) -> list[str]:
    """The simulated rig with the truth's friction, sensed as `sensing`, its observer of the
    truth's kind (`--set` overrides)."""
    rig = [*truth_sets(truth), f"encoder.counts_per_rev={sensing.counts}"]
    return [*rig, f"encoder.velocity_source={sensing.estimator}", f"observer.kind={truth['kind']}"]


def exact_model(truth: dict[str, Any]) -> dict[str, Any]:
    """A drawn truth as an observer model's values (a GMS contact's elements nested)."""
    exact = {k: v for k, v in truth.items() if not k.startswith("gms.")}
    if truth["kind"] == "gms":
        exact["gms"] = {"stiffness": truth["gms.stiffness"], "attraction": truth["gms.attraction"]}
    return exact


def closed_loop_mse(
    rig: list[str], kind: str, model: dict[str, Any], seeds: int, duration_s: float, tmp: Path
) -> list[float]:
    """The paper scenario's true-velocity mse on each of reference seeds 1…`seeds`, on the
    rig (`--set` overrides) with the observer built from `model`."""
    mse = []
    for seed in range(1, seeds + 1):
        run = [*rig, f"reference.seed={seed}", f"duration_s={duration_s}"]
        run.append("log.can_frames=false")
        observer = [f"{k}={v}" for k, v in observer_sets(model, kind).items()]
        config = load_config(None, [*run, *observer])
        mse.append(execute(config, tmp / "cl.mcap", record=False).stats.true_mse)
    return mse


def mse_ratio(ours: list[float], exact: list[float]) -> float:
    """The tracking ratio: the mean mse over the seeds, as identified over exact (a ratio
    of means: a seed on which both track badly weighs as much as it costs)."""
    return statistics.fmean(ours) / statistics.fmean(exact)


def tracking_ratio(
    rig: list[str],
    kind: str,
    exact: dict[str, Any],
    identified: dict[str, Any],
    seeds: int,
    duration_s: float,
    tmp: Path,
) -> float:
    """The identified observer's closed-loop mse over the exact one's, on the same seeds."""
    ours = closed_loop_mse(rig, kind, identified, seeds, duration_s, tmp)
    return mse_ratio(ours, closed_loop_mse(rig, kind, exact, seeds, duration_s, tmp))


def swapped_names(truth: dict[str, Any], written: dict[str, Any]) -> list[str]:
    """The written values a truth has (δ too where it was drawn at the paper's 2 and written
    otherwise; a negative side written where the truth has none)."""
    names = [k for k in truth if k != "kind"]
    if SHAPE not in truth and model_value(written, SHAPE) not in (None, PAPERS_SHAPE):
        names.append(SHAPE)
    names += [
        n for n in ("fc_negative", "fs_negative") if n not in truth and model_value(written, n)
    ]
    return names


def with_truth(written: dict[str, Any], truth: dict[str, Any], name: str) -> dict[str, Any]:
    """`written` with the one value `name` the truth's: its value, the paper's δ where the
    truth has no δ of its own, or no negative side where the truth has none (the config's)."""
    model = copy.deepcopy(written)
    value = truth.get(name, PAPERS_SHAPE if name == SHAPE else None)
    set_value(model, name, value)
    return model


def validate(
    truth: dict[str, Any], sensing: Sensing, seeds: int = 2, duration_s: float = 40.0
) -> Case:
    """Identify the truth at the sensing; then the paper scenario with the observer exact and
    as identified, on the same seeds and sensing."""
    kind = truth["kind"]
    rig = rig_sets(truth, sensing)
    case = Case(truth, sensing.name, sensing.counts)
    with tempfile.TemporaryDirectory() as tmp:
        try:
            result = identify(load_config(None, rig), kind, Path(tmp), say=lambda s: None)
        except Exception as exc:  # a truth identify cannot take is a result, not a crash
            case.error = f"{type(exc).__name__}: {exc}"
            return case
        _score(case, result)
        case.determined = result.decision is None or result.decision.determined
        case.wall_s = result.wall_seconds
        case.tracking_ratio = tracking_ratio(
            rig, kind, exact_model(truth), result.written, seeds, duration_s, Path(tmp)
        )
    return case


def _score(case: Case, result: Identified) -> None:
    """The values identify wrote, against the truth: the static curve's (the positive
    side's where the directions were written apart), and where the truth differs by
    direction the negative side's (the pooled values where identify wrote one curve)."""
    s, truth = result.static, case.truth
    case.estimate = {n: float(getattr(s, n)) for n in STATIC}
    case.interval = {n: s.interval[n] for n in STATIC}
    case.asymmetric = result.asymmetric
    case.path = result.decision.path if result.decision is not None else ""
    case.uncertain = tuple(result.uncertain)
    case.observer_named = result.observer_named()
    case.undetermined = result.undetermined
    for name, interval in result.contact_interval.items():
        case.estimate[name] = written_value(result.written, name)
        case.interval[name] = interval
    if SHAPE in truth:
        case.estimate[SHAPE] = s.exponent
        case.interval[SHAPE] = s.interval.get(SHAPE, (s.exponent, s.exponent))
    if "fc_negative" not in truth:
        return
    negative = result.sides.get("negative")
    for name in ("fc", "fs"):
        if negative is not None and result.asymmetric:
            case.estimate[f"{name}_negative"] = float(getattr(negative, name))
            case.interval[f"{name}_negative"] = negative.interval[name]
        else:
            case.estimate[f"{name}_negative"] = case.estimate[name]
            case.interval[f"{name}_negative"] = case.interval[name]


def variant(truth: dict[str, Any]) -> str:
    """Which of the draw's three kinds of contact a truth is."""
    if "fc_negative" in truth:
        return "by direction"
    if SHAPE in truth:
        return "another shape"
    return "paper's curve"


def summary(cases: list[Case]) -> list[dict[str, Any]]:
    """Per sensing and model, per parameter: the error's median and 90th percentile, the
    share within tolerance, the intervals' coverage and narrow misses; the tracking."""
    rows = []
    groups: dict[tuple[str, str, str], list[Case]] = {}
    for c in cases:
        groups.setdefault((c.sensing, c.truth["kind"], variant(c.truth)), []).append(c)
        groups.setdefault((c.sensing, c.truth["kind"], "all"), []).append(c)
    for (sensing, kind, shape), group in sorted(groups.items()):
        done = [c for c in group if not c.error]
        row: dict[str, Any] = {"sensing": sensing, "model": kind, "truths": len(group)}
        row["variant"] = shape
        row["failed"] = len(group) - len(done)
        # truths with a static value said not determined (the decision's Fs and vs among them)
        row["not_determined"] = sum(1 for c in done if any(map(c.flagged, STATIC)))
        for name in SCORED:
            scored = [c for c in done if name in c.estimate]
            if not scored:
                continue
            errors = sorted(abs(c.relative_error(name)) for c in scored)
            row[name] = {
                "truths": len(scored),
                "median_error": _quantile(errors, 0.5),
                "p90_error": _quantile(errors, 0.9),
                "within": _share([c.within(name) for c in scored]),
                "within_tolerance": _share([c.within_tolerance(name) for c in scored]),
                "not_determined": sum(1 for c in scored if c.flagged(name)),
                "covered": _share([c.covered(name) for c in scored]),
                "narrow_misses": sum(1 for c in scored if c.narrow_miss(name)),
            }
        ratios = sorted(c.tracking_ratio for c in done if math.isfinite(c.tracking_ratio))
        row["tracking_median"] = _quantile(ratios, 0.5)
        row["tracking_p90"] = _quantile(ratios, 0.9)
        row["tracking_within"] = _share([r <= TRACKING_TARGET[kind] for r in ratios])
        # the terms: within, or the report names the value that is uncertain
        row["tracking_within_or_named"] = _share(
            [
                c.tracking_ratio <= TRACKING_TARGET[kind] or bool(c.uncertain)
                for c in done
                if math.isfinite(c.tracking_ratio)
            ]
        )
        # how well the observer check tells: the misses it names a value on, and the
        # truths within their target it names one on all the same
        tracked = [c for c in done if math.isfinite(c.tracking_ratio)]
        misses = [c for c in tracked if c.tracking_ratio > TRACKING_TARGET[kind]]
        row["tracking_misses"] = len(misses)
        row["misses_checked_named"] = _share([bool(c.observer_named) for c in misses])
        row["within_checked_named"] = _share(
            [bool(c.observer_named) for c in tracked if c not in misses]
        )
        row["wall_s_median"] = _quantile(sorted(c.wall_s for c in done), 0.5)
        rows.append(row)
    return rows


def _quantile(values: list[float], q: float) -> float:
    return float(np.quantile(values, q)) if values else math.nan


def _percent(share: float) -> str:
    return "–" if math.isnan(share) else f"{100 * share:.0f} %"


def _share(flags: list[bool]) -> float:
    return sum(flags) / len(flags) if flags else math.nan


def format_summary(rows: list[dict[str, Any]]) -> str:
    lines = []
    for r in rows:
        lines.append(
            f"{r['sensing']}, {r['model']}, {r['variant']}: {r['truths']} truths "
            f"({r['failed']} failed, "
            f"{r['not_determined']} flagged not determined), identify {r['wall_s_median']:.0f} s "
            "wall (median)"
        )
        lines.append(
            f"  {'':<12}{'truths':>7}{'median err':>11}{'p90 err':>10}{'within':>8}{'covered':>9}"
            f"{'narrow misses':>15}{'flagged':>9}"
        )
        for name in SCORED:
            if name not in r:
                continue
            p = r[name]
            lines.append(
                f"  {name:<12}{p['truths']:>7}{100 * p['median_error']:>10.2f}%"
                f"{100 * p['p90_error']:>9.2f}%"
                f"{100 * p['within']:>7.0f}%{100 * p['covered']:>8.0f}%{p['narrow_misses']:>15}"
                f"{p['not_determined']:>9}"
            )
        lines.append(
            f"  observer tracking, identified / exact: median {r['tracking_median']:.2f}×, "
            f"p90 {r['tracking_p90']:.2f}×, within {TRACKING_TARGET[r['model']]:g}× in "
            f"{100 * r['tracking_within']:.0f} %; within or an uncertain value named in "
            f"{100 * r['tracking_within_or_named']:.0f} %"
        )
        if "tracking_misses" not in r:  # a figure from before the check
            continue
        lines.append(
            f"  observer check: names a value on {_percent(r['misses_checked_named'])} of the "
            f"{r['tracking_misses']} beyond {TRACKING_TARGET[r['model']]:g}×, and on "
            f"{_percent(r['within_checked_named'])} of those within"
        )
    return "\n".join(lines)
