"""What one simulation of a breakaway ramp costs the fit (rtctl.offline.breakaway_ode),
side by side with scipy's odeint (ODEPACK's LSODA) on the same right-hand side and
tolerances, and what a whole LuGre ramp fit with its δ scan costs; and what a GMS ramp's
climb to its fitted stretch costs, in closed form (rtctl.offline.gms_stuck) beside the
plant's steps it replaces; what one simulation of that ramp's stretch costs (its N equal
elements as one, EqualGmsFriction, beside GmsFriction's N), and one candidate as the fit
simulates it (BreakawaySimulator from the recording's start: in closed form while every
element stays stuck, by the plant's steps from there), and a whole GMS ramp fit.

    python tools/bench_breakaway.py [--repeats 5] [--counts 4096] [--exponent 2] [--sigma0 1000]

The ramp and its faster twin are run on the simulated rig with a LuGre contact of the
paper's shape (or of the Stribeck exponent `--exponent`: a δ other than 2 costs a power
where 2 costs a square; and of bristles as stiff as `--sigma0`, where the explicit steps
are many), the GMS ramp with a soft contact of elements (GMS_TRUTH); each figure is
the median of `--repeats` runs. Run it after tools/build_native.py to time the compiled
integrator and plant (the line `build` says which ran).
"""

from __future__ import annotations

import argparse
import math
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from scipy.integrate import odeint

from rtctl.app.arguments import number
from rtctl.app.identify import ramp_and_twin
from rtctl.app.provenance import build
from rtctl.config import FrictionParams, load_config
from rtctl.core.plant import Plant
from rtctl.core.plant_model import plant_parameters
from rtctl.friction.models import EqualGmsFriction, GmsFriction
from rtctl.offline import breakaway_ode as ode
from rtctl.offline.gms_stuck import stuck_approach
from rtctl.offline.identify_breakaway import BreakawaySimulator, BreakawayTrace, fit_breakaway
from rtctl.offline.identify_gms_ramp import StiffnessEvidence, fit_gms_ramp

TRUTH = {"fs": 0.33, "fc": 0.28, "vs": 0.01, "sigma0": 1000.0, "sigma1": 20.0, "sigma2": 0.0176}
GMS_TRUTH = {"fs": 0.3578, "fc": 0.2986, "vs": 0.0225, "sigma2": 0.0275, "gms.stiffness": 10.71}
SUBSTEPS = 2  # the GMS ramp fit's (identify_gms_ramp.fit_gms_ramp)


def _median_seconds(run: Callable[[], object], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        run()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=number(int, ge=1), default=5)
    parser.add_argument("--counts", type=number(int, ge=4, le=1 << 24), default=4096)
    parser.add_argument("--exponent", type=number(float, gt=0.0), default=2.0)
    parser.add_argument("--sigma0", type=number(float, gt=0.0, le=1e6), default=TRUTH["sigma0"])
    args = parser.parse_args()
    repeats, counts, exponent = int(args.repeats), int(args.counts), float(args.exponent)
    truth = {**TRUTH, "sigma0": float(args.sigma0)}
    sets = [f"sim.friction.{k}={v}" for k, v in truth.items()]
    sets.append(f"sim.friction.stribeck_exponent={exponent}")
    config = load_config(None, [*sets, f"encoder.counts_per_rev={counts}"])
    q = 2.0 * math.pi / counts
    plant = plant_parameters(config.plant)
    with tempfile.TemporaryDirectory() as tmp:
        paths = ramp_and_twin(config, Path(tmp))
        trace = BreakawayTrace.load(paths[0], q, TRUTH["fc"], 0.9, 12)
        contact = ode.LuGreContact(**truth, exponent=exponent)
        past_last = (trace.levels[-1] + 1.5) * q
        horizon = trace.u.size + 400
        ours = _median_seconds(
            lambda: ode.travelled(
                contact, plant, trace.u, trace.period, horizon, past_last, trace.rate
            ),
            repeats * 10,
        )
        dynamics = ode._Dynamics(contact, plant, trace.u.tolist(), trace.period)
        times = np.arange(horizon + 1) * trace.period
        y0 = [0.0, *ode.creeping(contact, float(trace.u[0]), trace.rate)]
        lsoda = _median_seconds(
            lambda: odeint(dynamics.rhs, y0, times, rtol=ode.RTOL, atol=ode.ATOL),
            repeats * 10,
        )
        fit = _median_seconds(
            lambda: fit_breakaway(
                paths[0],
                q,
                TRUTH["fc"],
                TRUTH["sigma2"],
                plant,
                exponent=exponent,
                companions=(paths[1],),
                scan=True,
            ),
            repeats,
        )
    print(
        f"build: {build()}; a ramp of {trace.u.size} cycles at {counts} counts,"
        f" δ {exponent:g}, σ0 {truth['sigma0']:g}"
    )
    print(
        f"one simulation: Dormand–Prince to the first sample past the last edge"
        f" {1e3 * ours:.2f} ms; odeint (LSODA), which cannot stop there, over the ramp"
        f" {1e3 * lsoda:.2f} ms"
    )
    print(f"one LuGre ramp fit with its twin and the δ scan: {fit:.2f} s")
    climb, closed, stepped = _gms_climb(counts, repeats)
    print(
        f"a GMS ramp's climb of {climb} cycles to its stretch: closed form {1e3 * closed:.2f} ms;"
        f" the plant's {SUBSTEPS} sub-steps a cycle {1e3 * stepped:.2f} ms"
    )
    stretch, each, equal, candidate, fit = _gms_stretch(counts, repeats)
    print(
        f"one simulation of that ramp's stretch of {stretch} cycles: its elements as one"
        f" (EqualGmsFriction) {1e3 * equal:.2f} ms; each element (GmsFriction) {1e3 * each:.2f}"
        f" ms"
    )
    print(
        f"one candidate as the fit simulates it, from the recording's start: of a stiffness"
        f" already tried {1e3 * candidate[0]:.2f} ms, of another {1e3 * candidate[1]:.2f} ms;"
        f" the ramp's fit (fit_gms_ramp, no twin) {fit:.2f} s"
    )


def _gms_climb(counts: int, repeats: int) -> tuple[int, float, float]:
    """The cycles of a GMS ramp's climb to 0.9·Fc and the median seconds it takes in closed
    form and by the plant's steps."""
    sets = [f"sim.friction.{k}={v}" for k, v in GMS_TRUTH.items()]
    config = load_config(None, ["sim.friction.kind=gms", *sets, f"encoder.counts_per_rev={counts}"])
    plant = plant_parameters(config.plant)
    gms = config.sim.friction.gms
    fc, sigma2 = GMS_TRUTH["fc"], GMS_TRUTH["sigma2"]
    with tempfile.TemporaryDirectory() as tmp:
        slow, _ = ramp_and_twin(config, Path(tmp))
        trace = BreakawayTrace.load(slow, 2.0 * math.pi / counts, fc, 0.9, 12)
    climb = trace.approach
    commands = climb.tolist()
    params = FrictionParams(fs=GMS_TRUTH["fs"], fc=fc, vs=GMS_TRUTH["vs"], sigma2=sigma2, gms=gms)

    def stepped() -> None:
        sim = Plant(plant, GmsFriction(params))
        sim.positions(commands, trace.period, SUBSTEPS, climb.size + 1, math.inf)

    closed = _median_seconds(
        lambda: stuck_approach(plant, gms, sigma2, fc, climb, trace.period, SUBSTEPS), repeats * 10
    )
    return climb.size, closed, _median_seconds(stepped, repeats * 10)


def _candidates(
    sim: BreakawaySimulator, start: np.ndarray, step: np.ndarray
) -> Callable[[], object]:
    """Each call simulates the next candidate, `step` on from the last (none is kept)."""
    tried = start

    def next_candidate() -> object:
        nonlocal tried
        tried = tried + step
        return sim.travelled(tried)

    return next_candidate


def _gms_stretch(counts: int, repeats: int) -> tuple[int, float, float, tuple[float, ...], float]:
    """The cycles of a GMS ramp's fitted stretch, the median seconds of one simulation of it
    with GmsFriction's elements and with EqualGmsFriction's one, of a candidate as the fit
    simulates it (of a stiffness tried before, and of another), and of the ramp's fit."""
    sets = [f"sim.friction.{k}={v}" for k, v in GMS_TRUTH.items()]
    config = load_config(None, ["sim.friction.kind=gms", *sets, f"encoder.counts_per_rev={counts}"])
    plant = plant_parameters(config.plant)
    gms = config.sim.friction.gms
    fc, sigma2 = GMS_TRUTH["fc"], GMS_TRUTH["sigma2"]
    q = 2.0 * math.pi / counts
    params = FrictionParams(fs=GMS_TRUTH["fs"], fc=fc, vs=GMS_TRUTH["vs"], sigma2=sigma2, gms=gms)
    with tempfile.TemporaryDirectory() as tmp:
        slow, _ = ramp_and_twin(config, Path(tmp))
        trace = BreakawayTrace.load(slow, q, fc, 0.9, 12)
        commands = trace.u.tolist()
        held = commands[0] / (gms.stiffness * gms.elements)

        def simulated(model: GmsFriction | EqualGmsFriction) -> None:
            model.load(held)
            Plant(plant, model).positions(commands, trace.period, SUBSTEPS, len(commands), math.inf)

        each = _median_seconds(lambda: simulated(GmsFriction(params)), repeats * 10)
        equal = _median_seconds(lambda: simulated(EqualGmsFriction(params)), repeats * 10)
        sim = BreakawaySimulator.of_ramp(
            slow, q, fc, sigma2, plant, gms, 0.9, 12, SUBSTEPS, 2.0, from_start=True
        )
        truth = np.array([GMS_TRUTH["fs"], GMS_TRUTH["vs"], math.log10(gms.stiffness), 0.0])
        candidate = tuple(
            _median_seconds(_candidates(sim, truth, np.array(step)), repeats * 10)
            for step in ([1e-7, 0.0, 0.0, 0.0], [1e-7, 0.0, 1e-7, 0.0])  # Fs; and the stiffness
        )
        k = gms.stiffness
        sine = StiffnessEvidence(k, (k / 1.2, k * 1.2), determined=True)
        fit = _median_seconds(
            lambda: fit_gms_ramp(slow, q, fc, sigma2, plant, gms, sine), max(1, repeats // 2)
        )
    return len(commands), each, equal, candidate, fit


if __name__ == "__main__":
    main()
