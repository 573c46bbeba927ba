"""What a GMS breakaway ramp's edges tell of vs, and what they need to be told: drawn GMS
truths' slow ramps fitted from the recording's start (BreakawaySimulator's from_start), once
with the truth's element stiffness and attraction held and once as the breakaway fit has to
(the config's attraction, the stiffness free).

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
VARIANTS = {
    "truth": "the truth's stiffness and attraction held",
    "config": "the config's attraction, the stiffness free",
}


def _grid_fit(sim: Any, fc: float, log_stiffness: float, free_stiffness: bool) -> Any:
    """Fs and the load's start at each vs of VS_GRID (the stiffness held), then the best two
    refined with vs (and the stiffness, where free) free too: the best refit."""
    first_edge = float(sim.trace.u[int(sim.trace.edge_times[0])])
    fs_start = max(first_edge, 1.02 * fc)
    grid = []
    for vs in VS_GRID:

        def at_vs(x: np.ndarray, vs: float = float(vs)) -> np.ndarray:
            residual: np.ndarray = sim.residual(np.array([x[0], vs, log_stiffness, x[1]]))
            return residual

        fitted = least_squares(
            at_vs,
            np.array([fs_start, 0.0]),
            bounds=([fc, -0.5], [10.0 * fc, 0.5]),
            x_scale=[0.05, 0.2],
            max_nfev=GRID_EVALUATIONS,
        )
        grid.append((float(fitted.cost), float(vs), fitted.x))
    grid.sort(key=lambda row: row[0])
    best = None
    for _, vs, (fs, start) in grid[:2]:
        if free_stiffness:
            fitted = least_squares(
                sim.residual,
                np.array([fs, vs, log_stiffness, start]),
                bounds=([fc, 1e-4, 0.5, -0.5], [10.0 * fc, 1.0, 2.5, 0.5]),
                x_scale=[0.05, 0.005, 0.3, 0.2],
                max_nfev=REFINE_EVALUATIONS,
            )
        else:

            def held(x: np.ndarray) -> np.ndarray:
                residual: np.ndarray = sim.residual(np.array([x[0], x[1], log_stiffness, x[2]]))
                return residual

            fitted = least_squares(
                held,
                np.array([fs, vs, start]),
                bounds=([fc, 1e-4, -0.5], [10.0 * fc, 1.0, 0.5]),
                x_scale=[0.05, 0.005, 0.2],
                max_nfev=REFINE_EVALUATIONS,
            )
            fitted.x = np.insert(fitted.x, 2, log_stiffness)
        if best is None or fitted.cost < best.cost:
            best = fitted
    return best


def study(truth: dict[str, Any], counts: int) -> dict[str, Any]:
    """One truth's slow ramp, recorded at `counts` with the model estimator, fitted both ways."""
    from rtctl.app.identify import ramp_and_twin
    from rtctl.app.identify_validation import truth_sets
    from rtctl.config import load_config
    from rtctl.core.plant_model import plant_parameters
    from rtctl.offline.identify_breakaway import GMS_STIFFNESS, BreakawaySimulator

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
        for variant in VARIANTS:
            held = variant == "truth"
            attraction = truth["gms.attraction"] if held else elements.attraction
            gms = dataclasses.replace(elements, attraction=attraction, fractions=None)
            sim = BreakawaySimulator.of_ramp(
                slow, q, fc, sigma2, plant, gms, 0.9, 12, 2, exponent, from_start=True
            )
            log_stiffness = math.log10(truth["gms.stiffness"]) if held else GMS_STIFFNESS
            t0 = time.perf_counter()
            best = _grid_fit(sim, fc, log_stiffness, free_stiffness=not held)
            out[variant] = {
                "fs": float(best.x[0]) / truth["fs"] - 1.0,
                "vs": float(best.x[1]) / truth["vs"] - 1.0,
                "stiffness": 10.0 ** float(best.x[2]) / truth["gms.stiffness"] - 1.0,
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
            "threaded": float(np.mean([c[variant]["rms_s"] < c["period_s"] for c in cases])),
            "wall_median_s": float(np.median([r["wall_s"] for r in rows])),
        }
    return summary


def render(data: dict[str, Any]) -> str:
    """The docs' figure: one row per variant."""
    lines = [
        f"{data['gms']} GMS truths drawn with seed {data['seed']}, each one's slow breakaway "
        f"ramp at {data['counts']} counts fitted from the recording's start; threaded: the "
        "edges missed by under a cycle (rms).",
        "",
        "| held | vs within 15 % | median abs vs error | largest | largest Fs error | threaded "
        "| median fit |",
        "|---|---|---|---|---|---|---|",
    ]
    for variant, row in data["summary"].items():
        lines.append(
            f"| {VARIANTS[variant]} | {100 * row['vs_within_15']:.0f} % "
            f"| {100 * row['vs_abs_median']:.1f} % | {100 * row['vs_abs_max']:.0f} % "
            f"| {100 * row['fs_abs_max']:.2f} % | {100 * row['threaded']:.0f} % "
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
