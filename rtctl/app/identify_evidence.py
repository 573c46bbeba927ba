"""The evidence `rtctl identify` decides on (rtctl.offline.identify_decide): each ramp's
breakaway fit, and each path's Fs and vs tested on the other path's experiments."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

from rtctl.app.identify_directions import RAMP_SIGN, mirrored
from rtctl.app.identify_plan import companion
from rtctl.config import RunConfig
from rtctl.config.models import GmsParams
from rtctl.core.plant_model import PlantParameters, plant_parameters
from rtctl.offline import identify_fit as fit
from rtctl.offline.breakaway_shape import scan_start
from rtctl.offline.identify_breakaway import BreakawayFit, fit_breakaway, predict_breakaway
from rtctl.offline.identify_contact import moving_travel
from rtctl.offline.identify_decide import PathEvidence, benefit, hull, overshoot, resolved
from rtctl.offline.identify_gms_ramp import StiffnessEvidence, fit_gms_ramp, stretch_counts


def breakaway_fits(
    config: RunConfig,
    model: str,
    files: dict[str, Path],
    commands: dict[str, float],
    curve_of: dict[str, fit.StaticFit],
    shapes: tuple[float, ...] = (),
    peaks: dict[str, float] | None = None,
    scan: bool = False,
    sine: StiffnessEvidence | None = None,
) -> dict[str, BreakawayFit]:
    """Each ramp that moved, fitted by simulation with the contact being identified (Fc, σ2
    and δ held from its static curve, `curve_of`: identify_directions.ramp_curves). A GMS
    contact has equal elements, as the fragment writes them (fractions are not identified).
    Each fit is repeated at the Stribeck exponents `shapes` (identify_fit.shape_ends of the
    staircase's δ), and its intervals span them. `peaks`, each ramp's largest command, is
    where a fit stuck from the usual starts starts again. A ramp's faster twin, where it
    ran (identify.fast_ramp_rate), is fitted with it. With `scan` (LuGre), the first ramp
    fitted scans δ (rtctl.offline.breakaway_shape) from the staircase's where that is
    plausible (breakaway_shape.scan_start), and the others are fitted at the δ it
    chose, repeated at its interval's ends: one scan costs a ramp's fit again, and the
    curve's shape is the contact's, not a direction's. A GMS contact's ramp is fitted from
    the recording's start with its elements' stiffness inside what the presliding sine
    allows (`sine`) and their attraction free (rtctl.offline.identify_gms_ramp); where
    its edges reject the δ held and free it, the others are fitted at that δ."""
    q = 2.0 * math.pi / config.encoder.counts_per_rev
    plant = plant_parameters(config.plant)
    gms = _gms(config, model)
    if gms is not None and sine is None:
        raise ValueError("a GMS contact's ramps are fitted with the presliding sine's stiffness")
    fits: dict[str, BreakawayFit] = {}
    for name, command in commands.items():
        if not math.isfinite(command):
            continue
        curve = curve_of[name]
        exponent, ends = curve.exponent, shapes
        scanned = ramps_shape(fits)
        if scan and scanned is None:
            exponent = scan_start(exponent)
        elif scanned is not None:
            exponent = scanned.exponent
            ends = fit.shape_ends(exponent, scanned.interval[fit.SHAPE])
        try:
            twins = tuple(p for p in [files.get(companion(name))] if p is not None)
            if gms is not None and sine is not None:
                near = next(iter(fits.values()), None)  # the other direction's
                fits[name] = fit_gms_ramp(
                    files[name],
                    q,
                    curve.fc,
                    curve.sigma2,
                    plant,
                    gms,
                    sine,
                    exponent,
                    near=near,
                    companions=twins,
                )
                continue
            fits[name] = fit_breakaway(
                files[name],
                q,
                curve.fc,
                curve.sigma2,
                plant,
                exponent=exponent,
                shapes=ends,
                peak=None if peaks is None else abs(peaks[name]),
                companions=twins,
                scan=scan and scanned is None,
            )
        except ValueError:
            continue  # too few counts moved to fit: this ramp gives no trajectory
    return fits


def ramps_shape(ramps: dict[str, BreakawayFit]) -> BreakawayFit | None:
    """The ramp whose fit chose δ, where one did: a LuGre ramp's scan (breakaway_fits'
    `scan`), or a GMS ramp whose edges rejected the δ held (identify_gms_ramp)."""
    return next((r for r in ramps.values() if fit.SHAPE in r.interval), None)


def _gms(config: RunConfig, model: str) -> GmsParams | None:
    return (
        dataclasses.replace(config.observer.model.gms, fractions=None) if model == "gms" else None
    )


def staircase_evidence(
    config: RunConfig,
    model: str,
    files: dict[str, Path],
    static: fit.StaticFit,
    ramps: dict[str, BreakawayFit],
    curve_of: dict[str, fit.StaticFit],
    commands: dict[str, float],
    peaks: dict[str, float],
) -> PathEvidence:
    """The staircase's Fs and vs against the ramps' count edges, each ramp predicted from its
    static curve (`curve_of`: its direction's where the staircase splits them; what the
    staircase does not determine fitted), next to the breakaway fit's own miss floored at a
    cycle's quantisation."""
    cross = scale = None
    if ramps:
        q = 2.0 * math.pi / config.encoder.counts_per_rev
        plant: PlantParameters = plant_parameters(config.plant)
        elements = _gms(config, model)
        misses = []
        for name, ramp in ramps.items():
            curve = curve_of[name]
            # a GMS ramp fitted from the recording's start, its attraction with it
            # (identify_gms_ramp): predicted so too, from that attraction
            gms, from_start = elements, False
            if elements is not None and math.isfinite(ramp.attraction):
                gms = dataclasses.replace(elements, attraction=ramp.attraction)
                from_start = True
            misses.append(
                predict_breakaway(
                    files[name],
                    q,
                    curve.fc,
                    curve.sigma2,
                    plant,
                    max(curve.fs, curve.fc),
                    curve.vs,
                    ramp.stiffness,
                    gms,
                    exponent=curve.exponent,
                    fs_range=benefit(curve.fs, curve.interval["fs"]),
                    vs_range=benefit(curve.vs, curve.interval["vs"]),
                    travel_counts=stretch_counts(q) if from_start else 12,
                    from_start=from_start,
                    start_at=(ramp.fs, ramp.vs) if from_start else None,
                )
            )
        cross = float(np.mean(misses))
        period = config.period_s
        scale = max(float(np.mean([r.rms for r in ramps.values()])), period / math.sqrt(12.0))
    interval = {k: static.interval[k] for k in ("fs", "vs")}
    moved, slid = _mean_abs(commands), _mean_abs(peaks)
    # each ramp's curve is its direction's where the staircase splits them, else the pooled
    return PathEvidence(
        "staircase",
        static.fs,
        static.vs,
        static.fc,
        interval,
        cross,
        scale,
        True,
        moved,
        slid,
        _overshoot(config),
        _loosest_fs(curve_of.values()),
    )


def breakaway_evidence(
    config: RunConfig,
    static: fit.StaticFit,
    sliding: list[fit.Level],
    damping_per_gain: float,
    ramps: dict[str, BreakawayFit],
    curve_of: dict[str, fit.StaticFit] | None,
    commands: dict[str, float],
    peaks: dict[str, float],
) -> PathEvidence:
    """The ramps' Fs and vs (both directions' mean; the intervals span both) against the
    staircase's slow sliding levels (below 3·vs, resolved on counts), next to the staircase
    fit's own residuals there, floored at its residual over all levels. Where the staircase
    splits the directions (`curve_of` each ramp's own curve, None where it does not), each
    ramp is tested on its direction's levels against that direction's fit, and the misses
    averaged."""
    q = 2.0 * math.pi / config.encoder.counts_per_rev
    fs = float(np.mean([r.fs for r in ramps.values()]))
    vs = float(np.mean([r.vs for r in ramps.values()]))
    interval = {name: hull(*(r.interval[name] for r in ramps.values())) for name in ("fs", "vs")}
    if curve_of is None:
        groups = [(sliding, static, fs, vs, interval)]
    else:
        groups = [
            (mirrored(sliding, RAMP_SIGN[name]), curve_of[name], r.fs, r.vs, r.interval)
            for name, r in ramps.items()
        ]
    tested = [
        _tested(lv, curve, g_fs, g_vs, g_iv, damping_per_gain, q)
        for lv, curve, g_fs, g_vs, g_iv in groups
    ]
    found = [t for t in tested if t is not None]
    cross = scale = None
    if found:
        cross = float(np.mean([c for c, _ in found]))
        scale = float(np.mean([s for _, s in found]))
    converged = all(r.converged for r in ramps.values())
    moved, slid = _mean_abs(commands), _mean_abs(peaks)
    return PathEvidence(
        "breakaway",
        fs,
        vs,
        static.fc,
        interval,
        cross,
        scale,
        converged,
        moved,
        slid,
        _overshoot(config),
        # where the staircase splits the directions, each ramp is its direction's, and the
        # pooled interval spans both directions' Fs: the ramps pin Fs as well as their less
        # sure one does, as the staircase is judged (staircase_evidence)
        math.nan if curve_of is None else _loosest_fs(ramps.values()),
    )


def _loosest_fs(fits: Iterable[fit.StaticFit | BreakawayFit]) -> float:
    """How closely a path split by direction pins Fs: its least sure direction's relative
    half-width (PathEvidence.fs_share; nan where there is none)."""
    return max((fit.half_width(f.fs, f.interval["fs"]) for f in fits), default=math.nan)


def _overshoot(config: RunConfig) -> float:
    """identify_decide.overshoot at this rig's ramps: its inertia (command units per rad/s²)
    and the travel that counts as moving (identify_contact.ramp_motion's)."""
    plant = plant_parameters(config.plant)
    ident = config.identify
    q = 2.0 * math.pi / config.encoder.counts_per_rev
    travel = moving_travel(q, ident.breakaway_counts, ident.breakaway_travel)
    return overshoot(plant.inertia / plant.input_gain, travel, ident.ramp_rate)


def _tested(
    sliding: list[fit.Level],
    curve: fit.StaticFit,
    fs: float,
    vs: float,
    interval: dict[str, tuple[float, float]],
    damping_per_gain: float,
    q: float,
) -> tuple[float, float] | None:
    """Fs and vs against the slow sliding levels of `curve`'s fit: their miss, and the
    curve's own there (floored at its residual over all levels); None with under two."""
    slow = [lv for lv in sliding if abs(lv.velocity) < 3.0 * vs and resolved(lv, q)]
    if len(slow) < 2:
        return None
    v = np.array([lv.velocity for lv in slow])
    f = np.array([lv.command - damping_per_gain * lv.velocity for lv in slow])
    ours = np.array([curve.fc, curve.fs, curve.vs, curve.sigma2])
    own = float(np.sqrt(np.mean((fit.static_curve(ours, v, curve.exponent) - f) ** 2)))
    return _within(curve, fs, vs, interval, v, f), max(own, curve.rms)


def _within(
    static: fit.StaticFit,
    fs: float,
    vs: float,
    interval: dict[str, tuple[float, float]],
    v: np.ndarray,
    f: np.ndarray,
) -> float:
    """The rms miss of the slow levels' friction by the ramps' Fs and vs, each free inside
    its 95 % interval as far as identify_decide.benefit allows (predict_breakaway does the
    same the other way)."""
    point = np.array([fs, vs])
    ranges = (benefit(fs, interval["fs"]), benefit(vs, interval["vs"]))
    free = [i for i, r in enumerate(ranges) if r is not None]

    def missed(p: np.ndarray) -> np.ndarray:
        fs_vs = point.copy()
        fs_vs[free] = p
        curve = fit.static_curve(
            np.array([static.fc, fs_vs[0], fs_vs[1], static.sigma2]), v, static.exponent
        )
        out: np.ndarray = curve - f
        return out

    if not free:
        return float(np.sqrt(np.mean(missed(np.empty(0)) ** 2)))
    lo = np.array([r[0] for r in ranges if r is not None])
    hi = np.array([r[1] for r in ranges if r is not None])
    result = least_squares(missed, np.clip(point[free], lo, hi), bounds=(lo, hi))
    return float(np.sqrt(np.mean(result.fun**2)))


def _mean_abs(commands: dict[str, float]) -> float:
    """The ramps' |command| (at first motion, or where they slid), their mean; nan where
    none moved."""
    moved = [abs(u) for u in commands.values() if math.isfinite(u)]
    return float(np.mean(moved)) if moved else math.nan
