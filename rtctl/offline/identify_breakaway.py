"""Fs, vs and the contact's stiffness from a breakaway ramp, by simulation: what pins Fs down
where the staircase cannot hold the slow levels (a coarse encoder).

A slow ramp breaks a LuGre contact away below Fs (it creeps under a sub-Fs force), by an
amount that depends on Fs, vs and σ0 together, and the trajectory after it spans many counts
even on a coarse encoder. What is fitted is the time of each count's first edge, against the
time the simulated position crosses that count's boundary (interpolated between cycles). A
count edge is the one exact fact a coarse encoder gives, to the cycle; the count itself is a
staircase of the parameters, flat almost everywhere, which leaves a least-squares fit of
counts stuck where it starts (vs 70 % off at 4 096 counts, where edge times land within 11 %).
Where in its first count the load started is unknown, so it is fitted too, and for LuGre the
bristles' damping ratio (the edges after breakaway see it, and trade it against vs). A LuGre
contact is simulated as the continuous model (rtctl.offline.breakaway_ode), a GMS one by the
plant's fixed steps.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import least_squares

from rtctl.config import FrictionParams
from rtctl.config.models import GmsParams
from rtctl.core.plant import Plant
from rtctl.core.plant_model import PlantParameters
from rtctl.friction.models import EqualGmsFriction, GmsFriction
from rtctl.offline import breakaway_ode as ode
from rtctl.offline.breakaway_shape import ShapeScan, scan_shapes, shape_floor
from rtctl.offline.gms_stuck import StuckTrajectory, stuck_trajectory
from rtctl.offline.identify_contact import lugre_damping
from rtctl.offline.identify_decide import hull
from rtctl.offline.identify_fit import (
    PLAUSIBLE_SHAPES,
    SHAPE,
    Z95,
    parameter_sd,
    read_columns,
    shape_profile,
)

DAMPING_RATIO = 0.25  # the bristles' damping ratio the written σ1 assumes (identify_contact)
# LuGre contacts run from lightly damped to critically damped (the ratios a validation draws
# its truths from too): a fit's damping ratio, and another path's prediction's, stay inside.
PROFILE_DAMPING_RATIOS = (0.1, 1.0)
# The ratio's profile: a fit at each, log-spaced across those ends. The edges trade the
# ratio against vs along a narrow curved valley (at 4 096 counts vs 24 % low at 0.1, within
# 5 % at the truth's 0.8, the edges missed by 4.6 ms against 0.9 ms) that a fit with the
# ratio free, started from 0.25, does not follow: it stopped 19 % off in vs. (Five ratios
# and a free refit from the best find what seven did, at two thirds of the cost.)
DAMPING_GRID = tuple(float(z) for z in np.geomspace(0.1, 1.0, 5))
# What the edges cannot show of the ratio: against the simulated rig, fits whose edges the
# profile bounded tightly chose 0.32 on bristles of 0.12, 0.34 on 0.18 and 0.99 on 0.87
# (65 536 counts, seed 2040's validation): no ratio's interval is narrower than a factor
# of this either way.
RATIO_MODEL_FACTOR = 2.0
# Each evaluation simulates the ramp (tens of milliseconds): a fit that has not settled in
# this many is wandering on a flat or rugged stretch of edge times, and more will not help;
# it is reported not converged and its intervals span the bounds searched. The profile
# refits start from the fit and move little.
MAX_EVALUATIONS = 200
PROFILE_EVALUATIONS = 60
# A refit at another Stribeck exponent moves further than one at another damping ratio and
# rarely settles inside the profile refits' budget; what it reached by this many is a bound
# on the best the edges allow at that δ, kept where the edges do not reject even that.
SHAPE_EVALUATIONS = 30
SHAPE_SCALE = 0.2  # δ's step in a fit with it free (least_squares' x_scale)
# Another path's values tested on a ramp (predict_breakaway) start where that path's fit
# put them and move only inside its intervals: this many evaluations tell a prediction that
# threads the edges from one that does not (an interval widened by a staircase's bias at a
# coarse encoder otherwise had them search 500 simulations a ramp).
PREDICT_EVALUATIONS = 60
PREDICT_ATTRACTIONS, PREDICT_FS_POINTS = 4, 7  # a GMS prediction's start grid (below)
# A fit whose edges miss by this many cycles (rms) has stopped in a valley of the wrong vs (a
# threading one misses by a third of a cycle): it is started again from the next vs, and the
# best kept. The edges trade vs against Fs and σ0; from vs 0.01 most fits find the floor.
STUCK_CYCLES = 5.0
VS_STARTS = (0.01, 0.003, 0.03)
LUGRE_STIFFNESS = 3.0  # where fits start, log10: σ0 ~1000
# The stiffness searched, log10 about LUGRE_STIFFNESS: 10-1e5, 20-30× past the plausible
# 300-5 000 either way. Past 1e5 the explicit integrator's steps shrink with 1/√σ0 and a
# simulation costs 10-100× one at a plausible σ0, while the ramps' edges cannot tell a
# contact that stiff from one at 1e5: its presliding travel Fs/σ0 is under a count even at
# 65 536. Searched to 1e6, a 1 024-count truth of σ0 4 700 wandered there for 3 375 of its
# 5 480 simulations and took 155 s; to 1e5, 27 s, with Fs 0.5 % and vs 5 % from the old.
LOG_STIFFNESS_SPAN = (-2.0, 2.0)
# ... the log10 σ0 every LuGre fit and prediction on a ramp stays inside
LUGRE_LOG_STIFFNESS = (
    LUGRE_STIFFNESS + LOG_STIFFNESS_SPAN[0],
    LUGRE_STIFFNESS + LOG_STIFFNESS_SPAN[1],
)
# a GMS contact's attraction searched, log10 (0.005-0.1: past the plausible 0.01-0.05 both ways)
GMS_LOG_ATTRACTION = (-2.3, -1.0)
# What the edges cannot show: the simulated contact is a model of the rig's, integrated
# another way. Against the simulated rig (its own fixed steps) a fit that threads the edges
# still lands up to 2 % off in vs at 65 536 counts and 9 % at 4 096, a cycle's quantisation
# apart from the truth's; no interval is narrower than these shares of its value (log10 σ0:
# ±0.05, 12 %). Fs: a curve of another shape than the one held (δ the staircase's, which a
# coarse encoder leaves at 2) put jointly fitted ramps' Fs 0.7-0.9 % off, their edges
# threaded, where the shape's refits were rejected (seed 2035, 30 LuGre truths at 4 096
# counts: 90 % within 0.92 %).
MODEL_SHARE = {"fs": 0.005, "vs": 0.10}
MODEL_LOG_STIFFNESS = 0.05
# Those floors (and a GMS ramp's, rtctl.offline.identify_gms_ramp) were measured at 4 096
# counts; a coarser encoder's ramp shows less, in proportion to its count (coarseness): at
# 1 024 counts LuGre breakaway fits put Fs 4.6-5.8 % high inside the unscaled ±0.5-0.7 %
# on two of seed 2057's 30 truths, and 1.9 % high inside ±0.5 % on a third.
FLOORS_COUNTS = 4096
# The Jacobian's finite differences, relative: above the adaptive integrator's own error
# (rtctl.offline.breakaway_ode), which at the default step of ~1e-8 is all they would see.
DIFF_STEP = 1e-5
# The motions kept (_position): a finite-difference Jacobian's base and its columns
KEPT_MOTIONS = 8
# The cycles before a ramp's fitted stretch its command's slope is read over (the ramp is a
# straight line there; a stretch starting at its first cycle has none, and starts at rest)
RATE_CYCLES = 10
CHI2_ONE_95 = 3.841459  # χ² of one degree of freedom at 95 %: a profile likelihood's bound


@dataclass(frozen=True)
class BreakawayFit:
    fs: float
    vs: float
    stiffness: float  # the contact's: LuGre's σ0, or each GMS element's k
    samples: int
    # 95 %, from the edge times' Jacobian, their scatter floored at a cycle's quantisation
    interval: dict[str, tuple[float, float]] = dataclasses.field(default_factory=dict)
    rms: float = math.nan  # the edges' times missed, s
    converged: bool = True  # False: MAX_EVALUATIONS spent without settling
    evaluations: int = 0  # simulations of the ramp the fit took
    # LuGre: the bristles' damping ratio the edges chose (DAMPING_RATIO where they were not
    # searched) and, in `interval`, the ratios they do not reject
    damping_ratio: float = DAMPING_RATIO
    # the Stribeck exponent the fit is at: the one held, or the one the edges chose where δ
    # was scanned (then its 95 % interval in `interval`)
    exponent: float = 2.0
    # GMS: the elements' attraction the edges chose (identify_gms_ramp; its interval in
    # `interval`), nan where it was held
    attraction: float = math.nan
    # the same direction's faster twins fitted with it (their edges threaded by the same
    # contact), and those that ran but no contact threads with it: experiments that
    # contradict each other, reported (GMS; a LuGre fit takes its twins in always)
    companions: int = 0
    contradicting: int = 0


@dataclass(frozen=True)
class BreakawayTrace:
    """One ramp as the fit sees it, mirrored to positive: the command from where it first
    exceeded start_share·Fc until the load had moved travel_counts, and the cycle of each
    count's first edge."""

    u: np.ndarray
    edge_times: np.ndarray  # in cycles from the start
    levels: np.ndarray  # the count boundaries crossed (the encoder rounds: mid-count)
    period: float
    # the command's slope in the RATE_CYCLES before the stretch starts, per second: the
    # contact creeps at it there (LuGre: breakaway_ode.creeping); 0, from rest
    rate: float = 0.0
    # the command from the recording's start up to the stretch (mirrored): a GMS contact's
    # elements, nearly undamped, ring from there on through the stretch (BreakawaySimulator's
    # from_start)
    approach: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0))

    @classmethod
    def load(
        cls, path: Path, rad_per_count: float, fc: float, start_share: float, travel_counts: int
    ) -> BreakawayTrace:
        c, _ = read_columns(path)
        x = c["position"] - c["position"][0]
        sign = 1.0 if np.max(x) >= -np.min(x) else -1.0  # the ramp's direction
        counts, u = np.round(sign * x / rad_per_count), sign * c["u"]
        # counted from where the trace starts: a soft contact's presliding can carry the
        # load travel_counts before the ramp reaches start_share·Fc (σ0 300 at 65 536 counts)
        loaded = np.flatnonzero(u > start_share * fc)
        if loaded.size < 10:
            raise ValueError(f"{path.name}: the ramp never reached {start_share:g}·Fc")
        start = int(loaded[0])
        before = max(start - RATE_CYCLES, 0)
        period = float(c["t"][1] - c["t"][0])
        rate = float(u[start] - u[before]) / ((start - before) * period) if start else 0.0
        counts = counts[start:] - counts[start]
        beyond = np.flatnonzero(counts >= travel_counts)
        end = int(beyond[0]) + 1 if beyond.size else counts.size
        approach = u[:start].copy()
        u, counts = u[start : start + end], counts[:end]
        edges = [n for n in range(1, travel_counts + 1) if np.any(counts >= n)]
        if len(edges) < 4:
            raise ValueError(f"{path.name}: the load moved {len(edges)} count(s); 4 are needed")
        edge_times = np.array([np.flatnonzero(counts >= n)[0] for n in edges], dtype=float)
        levels = np.array(edges, dtype=float) - 0.5
        return cls(u, edge_times, levels, period, rate, approach)


# _position's key: Fs, vs, log10 stiffness, damping ratio (LuGre), δ and the GMS elements
Simulated = tuple[float, float, float, float, float, GmsParams | None]
Approached = tuple[float, float, tuple[float, ...]]  # GMS elements' stiffness, damping, shares


class BreakawaySimulator:
    """The plant with the contact being identified (LuGre: Fc and σ2 held, σ1 by the damping
    choice; GMS: the given elements' damping, attraction and fractions kept), driven by the
    recorded command; `residual` is each edge's time missed, in seconds."""

    def __init__(
        self,
        trace: BreakawayTrace,
        rad_per_count: float,
        fc: float,
        sigma2: float,
        plant: PlantParameters,
        gms: GmsParams | None,
        substeps: int,
        zeta: float = DAMPING_RATIO,
        exponent: float = 2.0,
        from_start: bool = False,
    ) -> None:
        """`from_start` (GMS): each candidate is simulated from the recording's start, at rest
        with its elements unloaded, through the trace's approach, not from rest at the
        stretch's first command. Only that crosses the rig's edges at the true contact (from
        rest they were missed by 77-834 ms rms, seed 2035's truths at 4 096 counts); the
        breakaway fit does not use it yet: from its usual starts it stopped short more often
        (tools/study_gms_ramps.py)."""
        self.trace, self.q, self.fc, self.sigma2 = trace, rad_per_count, fc, sigma2
        self.zeta, self.exponent = zeta, exponent
        self.plant, self.gms, self.substeps = plant, gms, substeps
        self.from_start = from_start
        self.inertia = plant.inertia / plant.input_gain
        self.horizon = trace.u.size + 400  # a too-slow candidate still gets a finite residual
        # _position's, by the contact simulated: a caller may swap `gms` (another attraction)
        self._simulated: dict[Simulated, np.ndarray] = {}
        # from_start: the trace with every element stuck, by what the stuck elements see
        # (_stuck)
        self._stuck_paths: dict[Approached, StuckTrajectory | None] = {}

    @classmethod
    def of_ramp(
        cls,
        path: Path,
        rad_per_count: float,
        fc: float,
        sigma2: float,
        plant: PlantParameters,
        gms: GmsParams | None,
        start_share: float,
        travel_counts: int,
        substeps: int,
        exponent: float,
        from_start: bool = False,
    ) -> BreakawaySimulator:
        """The simulator of one recorded ramp (BreakawayTrace.load's stretch of it)."""
        trace = BreakawayTrace.load(path, rad_per_count, fc, start_share, travel_counts)
        return cls(
            trace,
            rad_per_count,
            fc,
            sigma2,
            plant,
            gms,
            substeps,
            exponent=exponent,
            from_start=from_start,
        )

    @classmethod
    def of_ramps(
        cls,
        paths: tuple[Path, ...],
        rad_per_count: float,
        fc: float,
        sigma2: float,
        plant: PlantParameters,
        gms: GmsParams | None,
        start_share: float,
        travel_counts: int,
        substeps: int,
        exponent: float,
        from_start: bool = False,
    ) -> list[BreakawaySimulator]:
        """The simulators of a ramp (the first of `paths`) and its companions at other
        rates: a companion that moved too few counts is left out, the ramp's own failure
        raised (BreakawayTrace.load's ValueError)."""
        sims = []
        for ramp in paths:
            try:
                sims.append(
                    cls.of_ramp(
                        ramp,
                        rad_per_count,
                        fc,
                        sigma2,
                        plant,
                        gms,
                        start_share,
                        travel_counts,
                        substeps,
                        exponent,
                        from_start,
                    )
                )
            except ValueError:
                if ramp == paths[0]:
                    raise
        return sims

    def travelled(self, params: np.ndarray) -> np.ndarray:
        """The simulated position in counts, cycle by cycle, until every boundary is crossed:
        params (Fs, vs, log10 stiffness, where in its first count the load started), and for
        LuGre the bristles' damping ratio where it is fitted too (else `zeta`), then δ where
        it is fitted too (else `exponent`)."""
        fs, vs, log_stiffness, offset = (float(x) for x in params[:4])
        zeta = float(params[4]) if params.size > 4 else self.zeta
        exponent = float(params[5]) if params.size > 5 else self.exponent
        position = self._position(fs, vs, log_stiffness, zeta, exponent)
        counts: np.ndarray = position / self.q + offset
        return counts

    def _position(
        self, fs: float, vs: float, log_stiffness: float, zeta: float, exponent: float
    ) -> np.ndarray:
        """The simulated position in rad, past the last boundary from any start in the first
        count. Where the load started shifts the counts, not the motion: the last few
        contacts' motions are kept, so a fit's finite differences in the start (and a joint
        fit's in the other ramps' starts) cost no simulation."""
        key = (fs, vs, log_stiffness, zeta if self.gms is None else 0.0, exponent, self.gms)
        position = self._simulated.get(key)
        if position is None:
            past_last = (self.trace.levels[-1] + 1.5) * self.q
            stiffness = 10.0**log_stiffness
            if self.gms is None:
                position = self._bristles(fs, vs, stiffness, zeta, exponent, past_last)
            else:
                position = self._elements(fs, vs, stiffness, exponent, past_last)
            if len(self._simulated) >= KEPT_MOTIONS:
                del self._simulated[next(iter(self._simulated))]  # the oldest
            self._simulated[key] = position
        return position

    def _bristles(
        self, fs: float, vs: float, sigma0: float, zeta: float, exponent: float, past_last: float
    ) -> np.ndarray:
        """LuGre, as the continuous model (rtctl.offline.breakaway_ode): position in rad."""
        bristles = ode.LuGreContact(
            fs=fs,
            fc=self.fc,
            vs=vs,
            sigma0=sigma0,
            sigma1=lugre_damping(sigma0, self.inertia, zeta),
            sigma2=self.sigma2,
            exponent=exponent,
        )
        trace = self.trace
        return ode.travelled(
            bristles, self.plant, trace.u, trace.period, self.horizon, past_last, trace.rate
        )

    def _elements(
        self, fs: float, vs: float, stiffness: float, exponent: float, past_last: float
    ) -> np.ndarray:
        """GMS, by the plant's fixed steps, from rest with every element stuck holding the
        trace's first command (or, `from_start`, from the recording's start): position in
        rad from where the stretch starts, one sample past `past_last` at most."""
        assert self.gms is not None
        gms = dataclasses.replace(self.gms, stiffness=stiffness)
        params = FrictionParams(
            fs=fs, fc=self.fc, vs=vs, sigma2=self.sigma2, gms=gms, stribeck_exponent=exponent
        )
        # equal shares (the ramp fits'): one element stands for all, the same bits faster
        equal = len(set(gms.alphas())) == 1
        elements = EqualGmsFriction(params) if equal else GmsFriction(params)
        sim = Plant(self.plant, elements)
        trace = self.trace
        if self.from_start and trace.approach.size:
            return self._from_start(sim, elements, gms, past_last)
        elements.load(float(trace.u[0]) / (stiffness * gms.elements))
        return self._stepped(sim, trace.u, self.horizon, past_last)

    def _stepped(
        self,
        sim: Plant,
        commands: np.ndarray,
        cycles: int,
        past_last: float,
        origin: float | None = None,
    ) -> np.ndarray:
        """`sim`'s positions from where it is, relative to `origin` (by default there),
        each of up to `cycles` cycles holding the next of `commands`, up to one sample past
        `past_last` from the origin."""
        origin = sim.position if origin is None else origin
        trace = self.trace
        moved = sim.positions(
            commands.tolist(), trace.period, self.substeps, cycles, past_last + origin
        )
        relative: np.ndarray = np.array(moved) - origin
        return relative

    def _from_start(
        self,
        sim: Plant,
        elements: GmsFriction | EqualGmsFriction,
        gms: GmsParams,
        past_last: float,
    ) -> np.ndarray:
        """`sim` driven from the recording's start, at rest with its elements unloaded. While
        every element stays stuck the motion depends on the elements' stiffness, damping and
        shares alone (Fs, vs and the attraction act on slipping elements): it is had in closed
        form (rtctl.offline.gms_stuck), kept for the next candidate of those, up to the first
        cycle in which an element of this candidate could reach its limit, and the plant's
        steps go on from there. The climb to Fs was most of each simulation: on a slow ramp
        to a contact of Fs 1.8·Fc, 12 000 cycles stepped a candidate, the elements stuck
        through all but the last few hundred."""
        trace = self.trace
        start = trace.approach.size
        path = self._stuck(gms)
        stuck = -1
        if path is not None:
            # the least g(v) at any speed the stuck load reaches (twice, for ω's peaks inside
            # a cycle): the static curve runs monotone from each side's Fs at rest
            speed = 2.0 * path.speed
            least = min(
                elements.g(speed),
                elements.g(-speed),
                elements.breakaway(1.0),
                elements.breakaway(-1.0),
            )
            stuck = path.stuck_for(min(gms.alphas()) * least / gms.stiffness)
        if path is None or stuck < start:
            # an element may slip on the approach: the plant, step by step, from rest
            self._stepped(sim, trace.approach, trace.approach.size + 1, math.inf)
            return self._stepped(sim, trace.u, self.horizon, past_last)
        end = min(stuck, start + trace.u.size)  # the commands held stuck, from the start
        origin = float(path.x[start - 1])
        # the position after each command from the stretch's start on (after `start`)
        creep: np.ndarray = path.x[start - 1 : end] - origin
        past = np.flatnonzero(creep[1:] > past_last)
        if past.size or creep.size >= self.horizon:
            return creep[: min(int(past[0]) + 2 if past.size else creep.size, self.horizon)]
        held = path.state(end)
        sim.position, sim.velocity = held.position, held.velocity
        sim.friction_force = held.friction_force
        elements.load(held.z)
        done = end - start
        rest = trace.u[done:] if done < trace.u.size else trace.u[-1:]
        stepped = self._stepped(sim, rest, self.horizon - done, past_last, origin)
        return np.concatenate([creep, stepped[1:]])  # its first is creep's last

    def _stuck(self, gms: GmsParams) -> StuckTrajectory | None:
        """The trace from the recording's start with every element of `gms` stuck, kept by
        what the stuck elements see for the next candidate of those."""
        key = (gms.stiffness, gms.damping, gms.alphas())
        if key not in self._stuck_paths:
            trace = self.trace
            commands = np.concatenate([trace.approach, trace.u])
            path = stuck_trajectory(
                self.plant, gms, self.sigma2, commands, trace.period, self.substeps
            )
            if len(self._stuck_paths) >= KEPT_MOTIONS:
                del self._stuck_paths[next(iter(self._stuck_paths))]  # the oldest
            self._stuck_paths[key] = path
        return self._stuck_paths[key]

    def placed_start(self, params: np.ndarray) -> float:
        """Where in its first count the load must have started (`travelled`'s 4th
        parameter) for the candidate `params` to cross the first edge when the rig did,
        half a cycle before the sample that showed it; within the count. A candidate that
        creeps to its first edges with every element stuck crosses them at times that
        move thousands of cycles a count: a start off by 0.005 counts missed them by 50
        cycles, and a fit from the count's middle did not find the valley."""
        at = np.array(params, dtype=float)
        at[3] = 0.0
        travelled = np.maximum.accumulate(self.travelled(at))
        when = float(self.trace.edge_times[0]) - 0.5
        reached = float(np.interp(when, np.arange(travelled.size), travelled))
        return min(max(float(self.trace.levels[0]) - reached, -0.5), 0.5)

    def residual(self, params: np.ndarray) -> np.ndarray:
        levels, horizon = self.trace.levels, self.horizon
        travelled = np.maximum.accumulate(self.travelled(params))  # first crossings
        k = np.searchsorted(travelled, levels, side="left")
        crossed = k < travelled.size
        kk = np.clip(k, 1, travelled.size - 1)
        before, after = travelled[kk - 1], travelled[kk]
        step = np.where(after > before, after - before, 1.0)
        when = np.where(k == 0, 0.0, kk - 1 + (levels - before) / step)
        # never crossed: past the horizon, by how far short it stayed
        when = np.where(crossed, when, horizon + 100.0 * (levels - travelled[-1]))
        miss: np.ndarray = (when - self.trace.edge_times) * self.trace.period
        return miss


class JointSimulator:
    """Ramps of one contact fitted together (identify.fast_ramp_rate's twins): one Fs, vs
    and stiffness (and damping ratio), each ramp where its load started in its first count.
    Its parameters: (Fs, vs, log10 stiffness, each ramp's start, [damping ratio]); its
    residual, every ramp's edges' in turn. A ramp alone leaves a stiff contact's vs loose,
    traded against Fs, σ0 and its start; two rates trade them differently (at 4 096 counts,
    eight drawn truths' vs within 7 % but one, against 4 of 8 within 15 % from one ramp)."""

    def __init__(self, ramps: list[BreakawaySimulator]) -> None:
        self.ramps = ramps
        self.trace = ramps[0].trace  # the first's commands start a stuck fit again
        self.inertia = ramps[0].inertia

    @property
    def zeta(self) -> float:
        return self.ramps[0].zeta

    @zeta.setter
    def zeta(self, value: float) -> None:
        for ramp in self.ramps:
            ramp.zeta = value

    @property
    def exponent(self) -> float:
        return self.ramps[0].exponent

    @exponent.setter
    def exponent(self, value: float) -> None:
        for ramp in self.ramps:
            ramp.exponent = value

    def residual(self, params: np.ndarray) -> np.ndarray:
        m = len(self.ramps)
        contact, starts, rest = params[:3], params[3 : 3 + m], params[3 + m :]
        return np.concatenate(
            [
                ramp.residual(np.concatenate([contact, starts[i : i + 1], rest]))
                for i, ramp in enumerate(self.ramps)
            ]
        )


Box = tuple[tuple[list[float], list[float]], list[float]]  # least_squares' bounds and x_scale


def fit_breakaway(
    path: Path,
    rad_per_count: float,
    fc: float,
    sigma2: float,
    plant: PlantParameters,
    start_share: float = 0.9,
    travel_counts: int = 12,
    substeps: int = 2,
    exponent: float = 2.0,
    shapes: tuple[float, ...] = (),
    peak: float | None = None,
    companions: tuple[Path, ...] = (),
    scan: bool = False,
) -> BreakawayFit:
    """Fs, vs and σ0 from one breakaway ramp by simulation: the plant with a LuGre contact
    (Fc and σ2 held from the staircase, σ1 by the damping choice), driven by the recorded
    command, from `start_share`·Fc until the load has moved `travel_counts` (a GMS
    contact's ramp: rtctl.offline.identify_gms_ramp). `peak`, the ramp's largest command (where the
    load slid: identify_contact.ramp_motion), is where a fit stuck from the usual starts
    starts again. `companions`, ramps of the same contact at other rates, are fitted with
    it (JointSimulator); one that moved too few counts is left out. With `scan`, a LuGre
    contact's Stribeck exponent is scanned (rtctl.offline.breakaway_shape) in place of the
    refits at `shapes`: the fit is the best δ's, and its intervals span the δ standing.

    (The method: this module's docstring.)"""
    ramps = BreakawaySimulator.of_ramps(
        (path, *companions),
        rad_per_count,
        fc,
        sigma2,
        plant,
        None,
        start_share,
        travel_counts,
        substeps,
        exponent,
    )
    sim = JointSimulator(ramps)
    trace = sim.trace
    fastest = max(10.0 * fc, 1.0)
    m = len(ramps)
    lower = [fc, 1e-4, LUGRE_LOG_STIFFNESS[0]] + [-0.5] * m
    upper = [fastest, 1.0, LUGRE_LOG_STIFFNESS[1]] + [0.5] * m
    scale = [0.05, 0.005, 0.3] + [0.2] * m
    # ... and with the bristles' damping ratio free too (LuGre's profile)
    lower_zeta, upper_zeta = (
        [*lower, PROFILE_DAMPING_RATIOS[0]],
        [*upper, PROFILE_DAMPING_RATIOS[1]],
    )
    scale_zeta = [*scale, 0.1]
    box: Box = ((lower, upper), scale)
    box_zeta: Box = ((lower_zeta, upper_zeta), scale_zeta)

    def box_of(fit: Any) -> Box:
        """The box of a fit's own parameters: with the damping ratio free, or not."""
        return box_zeta if fit.x.size > 3 + m else box

    evaluations = 0
    result = None
    for fs_start, vs_start in _starts(fc, trace, peak, fastest):
        tried = least_squares(
            sim.residual,
            np.array([fs_start, vs_start, LUGRE_STIFFNESS] + [0.0] * m),
            bounds=(lower, upper),
            x_scale=scale,
            max_nfev=MAX_EVALUATIONS,
            diff_step=DIFF_STEP,
        )
        evaluations += int(tried.nfev)
        if result is None or tried.cost < result.cost:
            result = tried
        if _threads(result, trace.period):
            break  # no other start needed
    assert result is not None
    converged = bool(result.status > 0)
    sd, rms = _edge_spread(result, trace)
    values = {"fs": [result.x[0]], "vs": [result.x[1]], "stiffness": [result.x[2]]}
    zeta, zeta_interval = DAMPING_RATIO, PROFILE_DAMPING_RATIOS
    if converged:
        profile = _damping_profile(sim, result, box, box_zeta)
        result, zeta = profile.best, profile.ratio
        evaluations += profile.spent
        zeta_interval = _ratio_interval(profile, trace)
        values = _profile_values(profile, zeta_interval)
        sd, rms = _edge_spread(result, trace)
    shape_interval = None
    if converged and scan:
        shape = _scanned(sim, result, zeta, box, box_zeta)
        evaluations += shape.spent
        if shape.profile is not None:  # another δ: the bristles' ratio profiled again there
            result, zeta = shape.profile.best, shape.profile.ratio
            zeta_interval = _ratio_interval(shape.profile, trace)
            values = _profile_values(shape.profile, zeta_interval)
        for name, scanned in _values_of([fit for _, fit in shape.scan.standing]).items():
            values[name] += scanned
        exponent, shape_interval = shape.scan.exponent, shape.scan.interval
        # δ and the ratio are freed together from the scan's: the edges trade the two along
        # a valley narrower than the grids the scan and the profile sample it on, and the
        # scan holds the ratio chosen at the δ it started from. On a truth of δ 3.46 and
        # ratio 0.32 the scan, at the ratio 0.98 chosen at δ 2, rejected 2.83 and 4 and kept
        # 2 with vs 63 % high; freed, the fit put δ at 3.50 and vs 1 % low (seed 2056 at
        # 4 096 counts). On a truth of δ 1.34 and ratio 0.43 the scan chose δ 1.41, where the
        # best ratio is 0.18, vs 10 % low (seed 2035). The free fit is taken only where the
        # edges reject the scan's: on contacts of the paper's 2 a free fit otherwise leaves
        # it for another δ inside the model's error. Nor where the free fit stops at the
        # ratio's bound: its edges' best lies past the plausible bristles, the model's error
        # traded into δ (at 1 024 counts two free fits at a ratio of 1 put vs 16-25 % off
        # where the scan's was within 7 %, seed 2056).
        free = _shape_and_ratio_free(sim, result, zeta, exponent, box_zeta)
        evaluations += int(free.nfev)
        if not _edges_allow(free, trace.period)(result) and _inside_ratios(free.x[3 + m]):
            result, zeta, exponent = free, float(free.x[3 + m]), float(free.x[4 + m])
            # no narrower than the scan's own floor about the δ written (SHAPE_MODEL_FACTOR)
            shape_interval = hull(shape_interval, shape_floor(exponent))
            # the ratio written is the free fit's, and no narrower than the model's
            # factor about it: the hull of the scan's interval with that point alone
            # ended 0.8 % above a free ratio of 0.417 on bristles of 0.426
            zeta_interval = hull(zeta_interval, _ratio_floor(zeta))
            for name, value in _values_of([free]).items():
                values[name] += value
            sim.zeta, sim.exponent = zeta, exponent
        sd, rms = _edge_spread(result, trace)
    elif converged:
        # The curve's δ is the staircase's, as loose as its levels leave it: the fit is
        # repeated at `shapes` (identify_fit.shape_ends), and the intervals cover those the
        # edges do not reject (a refit whose edges miss significantly worse: a profile
        # likelihood's bound at 95 %, the edges' scatter at least a cycle's quantisation).
        best = result
        (best_bounds, best_scale), allowed = box_of(best), _edges_allow(best, trace.period)

        def standing(shape: float) -> Any:
            nonlocal evaluations
            sim.exponent = shape
            at_shape = least_squares(
                sim.residual,
                best.x,
                bounds=best_bounds,
                x_scale=best_scale,
                max_nfev=SHAPE_EVALUATIONS,
                diff_step=DIFF_STEP,
            )
            evaluations += int(at_shape.nfev)
            return at_shape if allowed(at_shape) else None

        # Where an end is rejected, δ halfway to the held one is tried, as the staircase's
        # profile does: jointly fitted ramps reject the plausible ends (0.5, 4) of a contact
        # of δ 0.9, and its Fs, held at 2, was written 2.5 % low inside ±0.5 %.
        for at_shape in shape_profile(exponent, shapes, standing, halfway=True):
            for name, value in zip(("fs", "vs", "stiffness"), at_shape.x, strict=False):
                values[name].append(value)
        sim.exponent = exponent
    fs, vs, log_stiffness = result.x[:3]
    interval = {}
    coarse = coarseness(rad_per_count)
    for k, name in enumerate(("fs", "vs", "stiffness")):
        floor = (
            MODEL_LOG_STIFFNESS if name == "stiffness" else coarse * MODEL_SHARE[name] * result.x[k]
        )
        lo = min(min(values[name]) - Z95 * sd[k], result.x[k] - floor)
        hi = max(max(values[name]) + Z95 * sd[k], result.x[k] + floor)
        if not converged:  # not settled: the whole range searched, not a tight lie
            lo, hi = lower[k], upper[k]
        interval[name] = (float(lo), float(hi)) if name != "stiffness" else (_exp10(lo), _exp10(hi))
    if converged:
        along = _fs_along_vs(sim, result, interval["vs"], box_of(result))
        evaluations += along.spent
        interval["fs"] = hull(interval["fs"], along.fs)
    interval["damping_ratio"] = zeta_interval  # not settled (no profile): every plausible one
    if shape_interval is not None:
        interval[SHAPE] = shape_interval
    return BreakawayFit(
        float(fs),
        float(vs),
        float(10.0**log_stiffness),
        int(trace.u.size),
        interval,
        rms,
        converged,
        evaluations,
        float(zeta),
        float(exponent),
    )


@dataclass(frozen=True)
class AlongVs:
    fs: tuple[float, float]  # the least and most Fs of the refits the edges allow
    spent: int  # simulations


def _fs_along_vs(
    sim: JointSimulator, best: Any, vs_interval: tuple[float, float], box: Box
) -> AlongVs:
    """Fs refitted with vs held at its interval's ends (and halfway, geometrically), the rest
    free from `best`: the edges trade Fs against vs, so a vs they cannot rule out carries its
    Fs into Fs's interval. From the Jacobian alone, 1 024-count ramps' Fs were written 3.4 %
    and 4.6 % low inside ±0.5 % and ±1.3 % (seed 2047), where refits at vs held inside its
    interval threaded the edges as well with Fs at the truth."""
    (lower, upper), scale = box
    vs_best = float(best.x[1])
    lo = max(vs_interval[0], lower[1])
    hi = min(vs_interval[1], upper[1])
    held = [v for v in (lo, math.sqrt(lo * vs_best), math.sqrt(hi * vs_best), hi) if v != vs_best]
    allowed = _edges_allow(best, sim.trace.period)
    free_lower, free_upper = lower[:1] + lower[2:], upper[:1] + upper[2:]
    # a δ fitted free too is held where the simulator has it (the fit's)
    start = np.clip(np.delete(best.x[: len(lower)], 1), free_lower, free_upper)
    found, spent = [float(best.x[0])], 0
    for vs in held:

        def residual(x: np.ndarray, vs: float = vs) -> np.ndarray:
            return sim.residual(np.insert(x, 1, vs))

        refit = least_squares(
            residual,
            start,
            bounds=(free_lower, free_upper),
            x_scale=scale[:1] + scale[2:],
            max_nfev=PROFILE_EVALUATIONS,
            diff_step=DIFF_STEP,
        )
        spent += int(refit.nfev)
        if allowed(refit):
            found.append(float(refit.x[0]))
    return AlongVs((min(found), max(found)), spent)


@dataclass(frozen=True)
class DampingProfile:
    """The LuGre fit along the bristles' damping ratio (_damping_profile)."""

    best: Any  # a least_squares result; its x has the ratio appended where it was free
    ratio: float  # the best's
    standing: list[tuple[float, Any]]  # (ratio, fit) of those the edges do not reject
    held: float  # the ratio the first fit was held at
    free: Any  # the refit with the ratio free
    spent: int  # simulations
    fits: list[tuple[float, Any]]  # (ratio, fit) of every one tried, the held first


def _ratio_interval(profile: DampingProfile, trace: BreakawayTrace) -> tuple[float, float]:
    """The damping ratios the edges allow: the profile is sampled, so a bound lies between
    a ratio not rejected and the next one sampled, taken as that one; around the free
    refit, where it stands, its own spread (Z95 of its Jacobian's). Bounded by the standing
    ratios alone, σ1's intervals held the truth on 3 of 23 truths at 65 536 counts (seed
    2040's validation), some of no width with σ1 27 % and 61 % off."""
    sampled = sorted({*DAMPING_GRID, profile.held})
    ends: list[float] = []
    for zeta, fit in profile.standing:
        if fit is profile.free:
            spread = _edge_spread(fit, trace)[0][-1]
            ends += [zeta - Z95 * spread, zeta + Z95 * spread]
            continue
        below, above = [z for z in sampled if z < zeta], [z for z in sampled if z > zeta]
        ends += [max(below, default=zeta), min(above, default=zeta)]
    ends += _ratio_floor(profile.ratio)
    low, high = PROFILE_DAMPING_RATIOS
    return (max(min(ends), low), min(max(ends), high))


def _ratio_floor(zeta: float) -> tuple[float, float]:
    """The least interval a damping ratio the edges chose can have (RATIO_MODEL_FACTOR either
    way), inside the ratios searched."""
    low, high = PROFILE_DAMPING_RATIOS
    return (max(zeta / RATIO_MODEL_FACTOR, low), min(zeta * RATIO_MODEL_FACTOR, high))


def _damping_profile(sim: JointSimulator, held: Any, box: Box, box_zeta: Box) -> DampingProfile:
    """The LuGre fit along the bristles' damping ratio: refits at each of DAMPING_GRID,
    each started from its neighbour's (up from the held ratio, then down from it: the valley
    curves, and a refit from afar lands on its wall), then one with the ratio free from the
    best of them; which the edges do not reject is a profile likelihood's bound at 95 %, the
    edges' scatter at least a cycle's quantisation."""
    held_zeta = sim.zeta
    bounds, scale = box
    profile: list[tuple[float, Any]] = []
    for ratios in (
        [z for z in DAMPING_GRID if z >= held_zeta],
        [z for z in reversed(DAMPING_GRID) if z < held_zeta],
    ):
        x = held.x
        for zeta in ratios:
            sim.zeta = zeta
            fit = least_squares(
                sim.residual,
                x,
                bounds=bounds,
                x_scale=scale,
                max_nfev=PROFILE_EVALUATIONS,
                diff_step=DIFF_STEP,
            )
            profile.append((zeta, fit))
            x = fit.x
    sim.zeta = held_zeta
    zeta, nearest = min(profile, key=lambda item: float(item[1].cost))
    start = nearest if nearest.cost < held.cost else held
    free = least_squares(
        sim.residual,
        np.append(start.x, zeta if start is nearest else held_zeta),
        bounds=box_zeta[0],
        x_scale=box_zeta[1],
        max_nfev=PROFILE_EVALUATIONS,
        diff_step=DIFF_STEP,
    )
    fits = [(held_zeta, held), *profile, (float(free.x[-1]), free)]
    zeta_best, best = min(fits, key=lambda item: float(item[1].cost))
    allowed = _edges_allow(best, sim.trace.period)
    standing = [(z, fit) for z, fit in fits if allowed(fit)]
    spent = sum(int(fit.nfev) for _, fit in fits[1:])
    return DampingProfile(best, zeta_best, standing, held_zeta, free, spent, fits)


def _profile_values(profile: DampingProfile, ratios: tuple[float, float]) -> dict[str, list[float]]:
    """Fs, vs and log10 stiffness of the profile's fits at the ratios `ratios` holds (its
    interval, model floor included): the edges trade the ratio against vs, so a ratio they
    cannot rule out carries its vs into vs's interval. From the standing fits alone, vs's
    interval missed the truth on 4 of 30 drawn truths at 4 096 counts (seed 2035), each
    with σ1 34-81 % low."""
    lo, hi = ratios
    return _values_of([fit for zeta, fit in profile.fits if lo <= zeta <= hi])


def _values_of(fits: list[Any]) -> dict[str, list[float]]:
    """Fs, vs and log10 stiffness of each fit, by name."""
    return {
        name: [float(fit.x[k]) for fit in fits] for k, name in enumerate(("fs", "vs", "stiffness"))
    }


@dataclass(frozen=True)
class ScannedShape:
    scan: ShapeScan
    profile: DampingProfile | None  # at the scan's δ where it is not the one held

    @property
    def spent(self) -> int:
        return self.scan.spent + (0 if self.profile is None else self.profile.spent)


def _scanned(sim: JointSimulator, fit: Any, zeta: float, box: Box, box_zeta: Box) -> ScannedShape:
    """The ramp's δ scanned (rtctl.offline.breakaway_shape) from `fit`, the bristles held at
    the ratio `zeta` its damping profile chose; at another δ than the one held, the ratio's
    profile again there (the edges trade the ratio against vs, and vs against δ)."""
    held, m = sim.exponent, len(sim.ramps)
    sim.zeta = zeta
    (lower, upper), scale = box

    def refit(shape: float, x: np.ndarray, budget: int) -> Any:
        sim.exponent = shape
        return least_squares(
            sim.residual,
            x[: 3 + m],
            bounds=(lower, upper),
            x_scale=scale,
            max_nfev=budget,
            diff_step=DIFF_STEP,
        )

    period = sim.trace.period
    fresh = np.array([1.2 * sim.ramps[0].fc, VS_STARTS[0], LUGRE_STIFFNESS] + [0.0] * m)
    scan = scan_shapes(
        refit,
        held,
        fit,
        lambda best: _edges_allow(best, period),
        None if _threads(fit, period) else (fresh, lambda f: _threads(f, period)),
    )
    profile = None
    if scan.exponent != held:
        sim.exponent = scan.exponent
        profile = _damping_profile(sim, scan.best, box, box_zeta)
    sim.exponent, sim.zeta = scan.exponent, zeta
    return ScannedShape(scan, profile)


def _shape_and_ratio_free(
    sim: JointSimulator, fit: Any, zeta: float, exponent: float, box_zeta: Box
) -> Any:
    """The ramps refitted with δ and the bristles' damping ratio free too, from `fit` (at
    δ `exponent` and the ratio `zeta`, held). The edges trade the two along a valley
    narrower than the grids the scan and the profile sample it on: on a truth of δ 1.34
    and ratio 0.43 the scan chose δ 1.41 (the grid's), where the best ratio is 0.18 with
    vs 10 % low and the edges missed 15× worse than at the truth (4 096 counts, seed 2035)."""
    (lower, upper), scale = box_zeta
    low, high = PLAUSIBLE_SHAPES
    start = np.concatenate([fit.x[: len(lower) - 1], [zeta, exponent]])
    return least_squares(
        sim.residual,
        np.clip(start, [*lower, low], [*upper, high]),
        bounds=([*lower, low], [*upper, high]),
        x_scale=[*scale, SHAPE_SCALE],
        max_nfev=MAX_EVALUATIONS,
        diff_step=DIFF_STEP,
    )


def coarseness(rad_per_count: float) -> float:
    """How many of the FLOORS_COUNTS encoder's counts one count spans, at least 1: the
    scale of what one ramp cannot show (MODEL_SHARE, and a GMS ramp's floors)."""
    return max(1.0, rad_per_count * FLOORS_COUNTS / (2.0 * math.pi))


def _inside_ratios(zeta: float) -> bool:
    """Whether a fitted damping ratio is off PROFILE_DAMPING_RATIOS' bounds (by 1 %)."""
    low, high = PROFILE_DAMPING_RATIOS
    return 1.01 * low < zeta < high / 1.01


def _threads(result: Any, period: float, cycles: float = STUCK_CYCLES) -> bool:
    """Whether a fit threads the edges: missed by under `cycles` cycles (rms)."""
    return math.sqrt(2.0 * float(result.cost) / result.fun.size) < cycles * period


def _edges_allow(best: Any, period: float) -> Callable[[Any], bool]:
    """Whether the edges allow a refit beside `best` (a profile's): its edges missed not
    significantly worse, a profile likelihood's bound at 95 % with the edges' scatter at
    least a cycle's quantisation (period/√12)."""
    dof = max(1, best.fun.size - best.x.size)
    scatter = max(2.0 * float(best.cost) / dof, period**2 / 12.0)
    return lambda refit: 2.0 * (float(refit.cost) - float(best.cost)) / scatter <= CHI2_ONE_95


def _starts(
    fc: float, trace: BreakawayTrace, peak: float | None, fastest: float
) -> list[tuple[float, float]]:
    """Where the fit starts (Fs, vs), in order, until one threads the edges: Fs just above
    Fc and each of VS_STARTS, then Fs at the command of the first and of the second edge (a
    contact whose presliding spans a count slides at about the second's), then at the
    ramp's peak command. The first edge may be presliding, whose timing swings seconds for a
    tenth of a count of where the load started, and a fit from Fs far below the truth's can
    settle there with vs 5x off and edges missed by half a second (seen on a GMS contact at
    4 096 counts)."""
    starts = [(1.2 * fc, vs) for vs in VS_STARTS]
    commands = [float(trace.u[int(k)]) for k in trace.edge_times[:2]]
    if peak is not None and math.isfinite(peak):
        commands.append(peak)
    starts += [(min(max(u, fc), fastest), VS_STARTS[0]) for u in commands]
    return starts


def _exp10(log_value: float) -> float:
    """10 to the power, infinite past a float's range (an unbounded interval's end: the
    Jacobian of a fit the edges barely see), without numpy's overflow warning."""
    return math.inf if log_value > 300.0 else float(10.0**log_value)


def _edge_spread(result: Any, trace: BreakawayTrace) -> tuple[np.ndarray, float]:
    """The fit's standard deviations from its Jacobian, the edge times' scatter taken as at
    least a cycle's quantisation (period/√12): a fit that threads every edge exactly knows
    the edges only to the cycle they were seen in, not better."""
    n = result.x.size
    edges = result.fun.size  # every ramp's
    rms = float(np.sqrt(np.mean(result.fun**2)))
    scatter2 = max(float(result.fun @ result.fun) / max(1, edges - n), trace.period**2 / 12.0)
    # Misses that run together (what the model does not capture drifts from edge to edge)
    # are fewer independent facts than edges: the variance grows by (1 + ρ)/(1 − ρ), ρ
    # their lag-one correlation (at 65 536 counts a fit 2 % off had an interval of ±0.1 %).
    miss = result.fun - np.mean(result.fun)
    if edges > 3 and float(miss @ miss) > 0.0:
        rho = min(max(float(miss[1:] @ miss[:-1]) / float(miss @ miss), 0.0), 0.95)
        scatter2 *= (1.0 + rho) / (1.0 - rho)
    return parameter_sd(result.jac, scatter2), rms


def predict_breakaway(
    path: Path,
    rad_per_count: float,
    fc: float,
    sigma2: float,
    plant: PlantParameters,
    fs: float,
    vs: float,
    stiffness: float,
    gms: GmsParams | None = None,
    start_share: float = 0.9,
    travel_counts: int = 12,
    substeps: int = 2,
    exponent: float = 2.0,
    fs_range: tuple[float, float] | None = None,
    vs_range: tuple[float, float] | None = None,
    from_start: bool = False,
    start_at: tuple[float, float] | None = None,
) -> float:
    """How well a given contact predicts a ramp's edges: the rms of the edge times missed
    (s). Another path's Fs and vs tested against the breakaway experiments: each is what
    that path says only up to its 95 % interval, so each is free inside `fs_range`,
    `vs_range` (identify_decide.benefit's): a breakaway's timing moves 10 ms for 0.01 % of
    Fs at the default ramp, and a staircase's Fs 1 % off, inside its interval, would
    otherwise be rejected by 50×. `from_start`: a GMS contact simulated from the
    recording's start, as its ramp was fitted (identify_gms_ramp). `start_at`, the ramp's own
    fit's Fs and vs: where the free ones start, inside their ranges (a GMS ramp's edges lie
    in a valley about ±0.25 % wide in Fs, which a local search from the other path's values
    does not find: at 65 536 counts staircases whose ranges held the ramp's fit were
    rejected, and their better vs with them)."""
    sim = BreakawaySimulator.of_ramp(
        path,
        rad_per_count,
        fc,
        sigma2,
        plant,
        gms,
        start_share,
        travel_counts,
        substeps,
        exponent,
        from_start,
    )
    # What the other path does not determine is fitted: where the load started in its first
    # count, the contact's stiffness and (LuGre) its damping ratio, (GMS from the start) the
    # elements' attraction, which the ramp's own fit traded against its vs.
    lo_k, hi_k = math.log10(stiffness) - 2.0, math.log10(stiffness) + 2.0  # ±100×
    if gms is None:
        # No stiffer than a LuGre ramp's own fit searches (LUGRE_LOG_STIFFNESS): from a ramp
        # fitted at 6 900, a 1 024-count staircase's prediction searched up to 6·10⁵, where
        # a simulation costs 40 ms against 3 at a plausible σ0 (seed 2064's case 21: 472 of
        # its 492 simulations there, 20 of the identification's 62 s).
        lo_k, hi_k = max(lo_k, LUGRE_LOG_STIFFNESS[0]), min(hi_k, LUGRE_LOG_STIFFNESS[1])
    free = [(i, r) for i, r in ((0, fs_range), (1, vs_range)) if r is not None]
    elements = gms if from_start else None

    def missed(p: np.ndarray) -> np.ndarray:
        if gms is None:
            sim.zeta = float(p[2])
        if elements is not None:
            sim.gms = dataclasses.replace(elements, attraction=10.0 ** float(p[-1]))
        contact = np.array([fs, vs, p[1], p[0]])
        for j, (i, _) in enumerate(free):
            contact[i] = p[3 + j]
        return sim.residual(contact)

    start = [0.0, math.log10(stiffness), DAMPING_RATIO]
    lower = [-0.5, lo_k, PROFILE_DAMPING_RATIOS[0]]
    upper = [0.5, hi_k, PROFILE_DAMPING_RATIOS[1]]
    scale = [0.2, 0.3, 0.1]
    begin = (fs, vs) if start_at is None else start_at
    for i, (lo, hi) in free:
        start.append(min(max(begin[i], lo), hi))
        lower.append(lo)
        upper.append(hi)
        scale.append(0.25 * (hi - lo))
    x0 = np.array(start)
    if elements is not None:
        lower.append(GMS_LOG_ATTRACTION[0])
        upper.append(GMS_LOG_ATTRACTION[1])
        scale.append(0.3)
        # The ramp's own fit may sit where the other path's values are not: its attraction
        # at a bound, traded against a wrong vs, and a GMS ramp's edges lie in a valley
        # about ±0.25 % wide in Fs with a cliff on its high side. From the ramp fit's values
        # (clipped into the ranges) a local search stayed 70x off edges that the other
        # path's own Fs and vs thread to two cycles at any plausible attraction (a 65 536-count
        # staircase, seed 2035). So it starts from the best of a grid in Fs across its range
        # and in the attraction, each with only where the load started fitted (no simulation).
        x0 = np.array([*start, math.log10(elements.attraction)])
        # Fs, where free, is the first of the free values (p[3])
        fs_points = [math.nan] if fs_range is None else np.linspace(*fs_range, PREDICT_FS_POINTS)
        candidates = []
        for fs_point in fs_points:
            for log_a in np.linspace(*GMS_LOG_ATTRACTION, PREDICT_ATTRACTIONS):
                x = x0.copy()
                x[-1] = log_a
                if fs_range is not None:
                    x[3] = fs_point

                def at_start(offset: np.ndarray, x: np.ndarray = x) -> np.ndarray:
                    x[0] = offset[0]
                    return missed(x)

                placed = least_squares(at_start, x[:1], bounds=([-0.5], [0.5]))
                x[0] = placed.x[0]
                candidates.append((float(placed.cost), x))
        x0 = min(candidates, key=lambda c: c[0])[1]
    result = least_squares(
        missed,
        x0,
        bounds=(lower, upper),
        x_scale=scale,
        max_nfev=PREDICT_EVALUATIONS,  # where it has not settled, its best miss so far
        diff_step=DIFF_STEP if gms is None else None,
    )
    return float(np.sqrt(np.mean(result.fun**2)))
