"""How well breakaway ramps can pin Fs, vs and σ0 down on a drawn rig: the Cramér–Rao bound.

    python tools/breakaway_information.py --seed 2034 --index 0 --counts 4096 --rates 0.02 0.005

Each rate's positive ramp is run on the simulated rig (the truth drawn as the validation
draws it, rtctl.app.identify_validation.draw_truths), and the breakaway fit's model
(rtctl.offline.identify_breakaway) is differentiated at the truth: the edge times' Jacobian
in Fs, vs, log10 σ0 and where the load started in its first count, with the edges known to a
cycle's quantisation (period/√12). Printed per rate and for all rates fitted together (one
contact, each ramp its own start): the relative standard deviations no unbiased fit of those
edges can beat, and the model's miss at the truth (the simulated rig's own integration
against the continuous model the fit uses). A bound above the precision identify is held to
(vs ±15 %) says the experiment cannot show vs on that rig, whatever the fit.
"""

from __future__ import annotations

import argparse
import math
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import least_squares

from rtctl.app.identify_plan import plan
from rtctl.app.identify_validation import draw_truths, truth_sets
from rtctl.app.run import execute
from rtctl.config import load_config
from rtctl.core.plant_model import plant_parameters
from rtctl.offline.identify_breakaway import BreakawaySimulator
from rtctl.offline.identify_fit import parameter_sd


def _ramp(truth: dict[str, Any], counts: int, rate: float, folder: Path) -> BreakawaySimulator:
    sets = [*truth_sets(truth), f"encoder.counts_per_rev={counts}", "encoder.velocity_source=model"]
    sets += [f"identify.ramp_rate={rate}", "identify.fast_ramp_rate=0"]
    sets += ["identify.max_total_s=100000"]
    config = load_config(None, sets)
    ramp = next(e for e in plan(config) if e.name == "breakaway+")
    path = folder / f"breakaway-{rate:g}.mcap"
    execute(ramp.config, path)
    fc, sigma2 = float(truth["fc"]), float(truth["sigma2"])
    exponent = float(truth.get("stribeck_exponent", 2.0))
    q = 2.0 * math.pi / counts
    plant = plant_parameters(config.plant)
    sim = BreakawaySimulator.of_ramp(path, q, fc, sigma2, plant, None, 0.9, 12, 2, exponent)
    sigma0, sigma1 = float(truth["sigma0"]), float(truth["sigma1"])
    sim.zeta = sigma1 / (2.0 * math.sqrt(sigma0 * sim.inertia))
    return sim


def _jacobian(sim: BreakawaySimulator, at: np.ndarray) -> np.ndarray:
    """The edge times' derivatives by central differences: relative steps in Fs and vs,
    absolute in log10 σ0 and the start."""
    columns = []
    for k in range(at.size):
        step = 1e-4 * abs(at[k]) if k < 2 else 1e-3
        up, down = at.copy(), at.copy()
        up[k] += step
        down[k] -= step
        columns.append((sim.residual(up) - sim.residual(down)) / (2.0 * step))
    return np.array(columns).T


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, required=True, help="the draw's seed")
    parser.add_argument("--index", type=int, required=True, help="the truth's place in the draw")
    parser.add_argument("--counts", type=int, default=4096)
    parser.add_argument("--rates", type=float, nargs="+", default=[0.02, 0.005])
    args = parser.parse_args()
    truth = draw_truths(args.seed, 30, 15)[args.index]
    if truth["kind"] != "lugre":
        parser.error("the bound is for LuGre truths (the fit's continuous model)")
    contact = np.array([truth["fs"], truth["vs"], math.log10(truth["sigma0"])])
    print({k: round(v, 5) if isinstance(v, float) else v for k, v in truth.items()})
    blocks = []
    with tempfile.TemporaryDirectory() as tmp:
        sims = [_ramp(truth, args.counts, rate, Path(tmp)) for rate in args.rates]
    for rate, sim in zip(args.rates, sims, strict=True):
        # where in its first count the load started is not known: the best at the truth
        start = least_squares(
            lambda p, sim=sim: sim.residual(np.append(contact, p)), [0.0], bounds=([-0.5], [0.5])
        )
        miss = 1e3 * math.sqrt(float(np.mean(start.fun**2)))
        jac = _jacobian(sim, np.append(contact, start.x))
        blocks.append(jac)
        sd = _bound(jac, sim.trace.period)
        print(f"rate {rate:g}/s: {_said(sd, truth)}; the model misses the edges by {miss:.2f} ms")
    if len(blocks) > 1:
        rows = []
        for i, jac in enumerate(blocks):
            wide = np.zeros((jac.shape[0], 3 + len(blocks)))
            wide[:, :3], wide[:, 3 + i] = jac[:, :3], jac[:, 3]
            rows.append(wide)
        sd = _bound(np.vstack(rows), sims[0].trace.period)
        print(f"all rates together: {_said(sd, truth)}")


def _bound(jac: np.ndarray, period: float) -> np.ndarray:
    """The contact's standard deviations (Fs, vs, log10 σ0) from the Jacobian, each ramp's
    start a column of its own (marginalised by the inverse)."""
    sd: np.ndarray = parameter_sd(jac, period**2 / 12.0)[:3]
    return sd


def _said(sd: np.ndarray, truth: dict[str, Any]) -> str:
    fs, vs = float(truth["fs"]), float(truth["vs"])
    return f"sd Fs {100 * sd[0] / fs:.3g} %, vs {100 * sd[1] / vs:.3g} %, log10 σ0 {sd[2]:.3g}"


if __name__ == "__main__":
    main()
