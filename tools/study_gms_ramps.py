"""What a GMS breakaway ramp's edges tell of vs, and what they need to be told: drawn GMS
truths' slow ramps fitted from the recording's start (BreakawaySimulator's from_start): with the
truth's element stiffness and attraction held; with its stiffness held and the attraction
fitted; with the config's attraction held and the stiffness fitted, as the breakaway fit has
it; and with both fitted.

A GMS ramp's edges land on a sharp, cliffed valley in (Fs, vs): a fit from one start stops
short of it, so vs is searched on a grid (Fs and where the load started fitted at each), and
the best two points are refined with everything free. The figures say whether vs's error is
the optimiser's, the model's or the unknowns' it trades against.

    python tools/study_gms_ramps.py --seed 2050 [--gms 15] [--counts 4096] [--jobs 2]
        [--json FILE]
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import multiprocessing as mp
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import least_squares

VS_GRID = np.geomspace(0.003, 0.06, 14)  # past the drawn range's ends (0.004-0.04)
GRID_EVALUATIONS, REFINE_EVALUATIONS = 40, 200
TRAVEL_COUNTS = 12  # the breakaway fit's stretch (fit_breakaway's travel_counts)
FREE_STIFFNESS = 1.5  # where a fitted stiffness starts, log10 (each element's k ~30)
VARIANTS = {  # held at the truth's: the stiffness, the attraction; where free, fitted
    "held": ("the truth's stiffness and attraction held", True, True, False),
    "stiffness": ("the truth's stiffness held, the attraction fitted", True, False, True),
    "config": ("the config's attraction held, the stiffness fitted", False, False, False),
    "free": ("the stiffness and the attraction fitted", False, False, True),
    # the stiffness read off the climb's presliding edges where it spans two (climb_stiffness),
    # else fitted; the attraction fitted
    "climb": ("the climb's stiffness held, the attraction fitted", False, False, True),
}


def _grid_fit(
    sim: Any, fc: float, log_stiffness: float, free_stiffness: bool, free_attraction: bool
) -> Any:
    """Fs and the load's start at each vs of VS_GRID (the stiffness and attraction as given),
    then the best two refined with vs, and the stiffness and the attraction where free, free
    too: the best refit, its x (Fs, vs, log10 stiffness, start, log10 attraction)."""
    elements = sim.gms
    log_attraction = math.log10(elements.attraction)
    free = [True, True, free_stiffness, True, free_attraction]
    lower = [fc, 1e-4, 0.5, -0.5, -2.3]
    upper = [10.0 * fc, 1.0, 2.5, 0.5, -1.0]
    scale = [0.05, 0.005, 0.3, 0.2, 0.3]

    def residual(x: np.ndarray) -> np.ndarray:
        sim.gms = dataclasses.replace(elements, attraction=10.0 ** float(x[4]))
        miss: np.ndarray = sim.residual(x[:4])
        return miss

    def fit(x0: np.ndarray, mask: list[bool], evaluations: int) -> Any:
        index = [i for i, f in enumerate(mask) if f]

        def part(y: np.ndarray) -> np.ndarray:
            x = x0.copy()
            x[index] = y
            return residual(x)

        fitted = least_squares(
            part,
            x0[index],
            bounds=([lower[i] for i in index], [upper[i] for i in index]),
            x_scale=[scale[i] for i in index],
            max_nfev=evaluations,
        )
        x = x0.copy()
        x[index] = fitted.x
        fitted.x = x
        return fitted

    first_edge = float(sim.trace.u[int(sim.trace.edge_times[0])])
    fs_start = max(first_edge, 1.02 * fc)
    grid = []
    for vs in VS_GRID:
        x0 = np.array([fs_start, vs, log_stiffness, 0.0, log_attraction])
        grid.append(fit(x0, [True, False, False, True, False], GRID_EVALUATIONS))
    grid.sort(key=lambda fitted: float(fitted.cost))
    refits = [fit(start.x, free, REFINE_EVALUATIONS) for start in grid[:2]]
    return min(refits, key=lambda fitted: float(fitted.cost))


def study(truth: dict[str, Any], counts: int) -> dict[str, Any]:
    """One truth's slow ramp, recorded at `counts` with the model estimator, fitted both ways."""
    from rtctl.app.identify import ramp_and_twin
    from rtctl.app.identify_validation import truth_sets
    from rtctl.config import load_config
    from rtctl.core.plant_model import plant_parameters
    from rtctl.offline.identify_breakaway import BreakawaySimulator
    from rtctl.offline.identify_gms_ramp import climb_stiffness

    sets = [*truth_sets(truth), f"encoder.counts_per_rev={counts}"]
    config = load_config(None, [*sets, "encoder.velocity_source=model", "observer.kind=gms"])
    q = 2.0 * math.pi / counts
    plant = plant_parameters(config.plant)
    elements = config.observer.model.gms
    fc, sigma2 = truth["fc"], truth["sigma2"]
    exponent = truth.get("stribeck_exponent", 2.0)
    out: dict[str, Any] = {"truth": truth, "period_s": config.period_s}
    with tempfile.TemporaryDirectory() as folder:
        slow, _ = ramp_and_twin(config, Path(folder))
        climbed = climb_stiffness(slow, q, fc, elements.elements, TRAVEL_COUNTS)
        out["climb_stiffness"] = None if climbed is None else climbed / truth["gms.stiffness"] - 1
        for variant, (_, stiffness_held, attraction_held, attraction_free) in VARIANTS.items():
            attraction = truth["gms.attraction"] if attraction_held else elements.attraction
            gms = dataclasses.replace(elements, attraction=attraction, fractions=None)
            sim = BreakawaySimulator.of_ramp(
                slow, q, fc, sigma2, plant, gms, 0.9, TRAVEL_COUNTS, 2, exponent, from_start=True
            )
            log_stiffness = math.log10(truth["gms.stiffness"]) if stiffness_held else FREE_STIFFNESS
            if variant == "climb" and climbed is not None:
                log_stiffness, stiffness_held = math.log10(climbed), True
            t0 = time.perf_counter()
            best = _grid_fit(sim, fc, log_stiffness, not stiffness_held, attraction_free)
            out[variant] = {
                "fs": float(best.x[0]) / truth["fs"] - 1.0,
                "vs": float(best.x[1]) / truth["vs"] - 1.0,
                "stiffness": 10.0 ** float(best.x[2]) / truth["gms.stiffness"] - 1.0,
                "attraction": 10.0 ** float(best.x[4]) / truth["gms.attraction"] - 1.0,
                "rms_s": float(np.sqrt(np.mean(best.fun**2))),
                "wall_s": time.perf_counter() - t0,
            }
    return out


def summarise(cases: list[dict[str, Any]]) -> dict[str, Any]:
    """Per variant: vs's and Fs's errors' distribution, the edges' rms, the fits' cost."""
    summary: dict[str, Any] = {}
    for variant in VARIANTS:
        rows = [c[variant] for c in cases]
        vs = np.abs([r["vs"] for r in rows])
        summary[variant] = {
            "vs_within_15": float(np.mean(vs <= 0.15)),
            "vs_abs_median": float(np.median(vs)),
            "vs_abs_max": float(np.max(vs)),
            "fs_abs_max": float(np.max(np.abs([r["fs"] for r in rows]))),
            "attraction_abs_median": float(np.median(np.abs([r["attraction"] for r in rows]))),
            "threaded": float(np.mean([c[variant]["rms_s"] < c["period_s"] for c in cases])),
            "wall_median_s": float(np.median([r["wall_s"] for r in rows])),
        }
    return summary


def render(data: dict[str, Any]) -> str:
    """The docs' figure: one row per variant."""
    read = [c["climb_stiffness"] for c in data["cases"] if c["climb_stiffness"] is not None]
    climb = (
        f" The climb spanned two edges on {len(read)} of {len(data['cases'])} ramps, its "
        f"stiffness off by at most {100 * max(map(abs, read)):.0f} % there."
        if read
        else " The climb spanned two edges on none of the ramps."
    )
    lines = [
        f"{data['gms']} GMS truths drawn with seed {data['seed']}, each one's slow breakaway "
        f"ramp at {data['counts']} counts fitted from the recording's start; threaded: the "
        "edges missed by under a cycle (rms)." + climb,
        "",
        "| held | vs within 15 % | median abs vs error | largest | largest Fs error "
        "| median abs attraction error | threaded | median fit |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for variant, row in data["summary"].items():
        lines.append(
            f"| {VARIANTS[variant][0]} | {100 * row['vs_within_15']:.0f} % "
            f"| {100 * row['vs_abs_median']:.1f} % | {100 * row['vs_abs_max']:.0f} % "
            f"| {100 * row['fs_abs_max']:.2f} % | {100 * row['attraction_abs_median']:.0f} % "
            f"| {100 * row['threaded']:.0f} % "
            f"| {row['wall_median_s']:.1f} s |"
        )
    return "\n".join(lines)


def main() -> None:
    from rtctl.app.identify_validation import draw_truths
    from rtctl.app.provenance import write_figure

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, required=True, help="the draw's seed")
    parser.add_argument("--gms", type=int, default=15, help="GMS truths drawn")
    parser.add_argument("--counts", type=int, default=4096, help="the encoder's counts a turn")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--json", type=Path, help="write the figure for the docs")
    args = parser.parse_args()
    if args.gms < 1 or args.counts < 1 or args.jobs < 1:
        parser.error("--gms, --counts and --jobs take a positive whole number")
    truths = draw_truths(args.seed, 0, args.gms)
    with ProcessPoolExecutor(args.jobs, mp_context=mp.get_context("spawn")) as pool:
        cases = list(pool.map(study, truths, [args.counts] * len(truths)))
    for i, case in enumerate(cases, 1):
        shown = "; ".join(
            f"{variant}: vs {100 * case[variant]['vs']:+.1f} %, Fs {100 * case[variant]['fs']:+.2f}"
            f" %, edges {1e3 * case[variant]['rms_s']:.2f} ms"
            for variant in VARIANTS
        )
        print(f"[{i}/{len(cases)}] {shown}", flush=True)
    data = {
        "seed": args.seed,
        "gms": args.gms,
        "counts": args.counts,
        "summary": summarise(cases),
        "cases": cases,
    }
    print(render(data))
    if args.json:
        write_figure(args.json, "study_gms_ramps", data)


if __name__ == "__main__":
    main()
