"""`rtctl paper`: the paper's Table II through the full CAN stack, over several seeds.

The four schemes of one seed share the reference noise (a paired comparison); runs are spread
over worker processes, one per core by default.
"""

from __future__ import annotations

import json
import math
import os
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path

from rtctl.config import load_config
from rtctl.config.shipped import config_dir

# (name, config file, the paper's mse ×1e-6, the paper's max |error| ×1e-4)
SCHEMES = (
    ("PI, no friction", "pi-nofriction", 1.7187, 47.0),
    ("PI, with friction", "pi-friction", 101.42, 543.0),
    ("PI + LuGre observer", "pi-lugre", 1.3738, 47.0),
    ("PI + GMS observer", "pi-gms", 1.6553, 50.0),
)


@dataclass(frozen=True)
class Job:
    scheme: str
    seed: int
    duration_s: float
    out: str


def _run_job(job: Job) -> dict[str, object]:
    from rtctl.app.run import execute

    path = config_dir() / "paper" / f"{job.scheme}.yaml"
    config = load_config(path, [f"reference.seed={job.seed}", f"duration_s={job.duration_s}"])
    result = execute(config, Path(job.out))
    return {
        "scheme": job.scheme,
        "seed": job.seed,
        "duration_s": job.duration_s,
        # Against the plant's true velocity (the headline), and as the controller measured it.
        "mse": result.stats.true_mse,
        "max_abs_error": result.stats.max_abs_true_error,
        "measured_mse": result.stats.mse,
        "measured_max_abs_error": result.stats.max_abs_error,
        "cycles": result.stats.cycles,
        "stop_reason": result.stats.stop_reason,
        "lost_feedback": result.stats.lost_feedback,
        "wall_s": result.wall_s,
        "mcap": job.out,
    }


def _mean_sd(values: list[float]) -> tuple[float, float]:
    if not values:
        return math.nan, math.nan
    sd = statistics.stdev(values) if len(values) > 1 else 0.0
    return statistics.fmean(values), sd


def format_table(runs: list[dict[str, object]]) -> str:
    """Table II: ours against the plant's true velocity, the measured mse beside it."""
    lines = [
        f"{'scheme':<22}{'mse ×1e-6 (paper)':>19}{'mse ×1e-6 (ours)':>22}"
        f"{'max ×1e-4 (paper)':>19}{'max ×1e-4 (ours)':>20}{'mse / PI no fr.':>17}"
        f"{'measured mse ×1e-6':>20}",
    ]
    base = None
    for name, scheme, paper_mse, paper_max in SCHEMES:
        mine = [r for r in runs if r["scheme"] == scheme]
        mse_m, mse_sd = _mean_sd([float(str(r["mse"])) * 1e6 for r in mine])
        max_m, max_sd = _mean_sd([float(str(r["max_abs_error"])) * 1e4 for r in mine])
        measured, _ = _mean_sd([float(str(r["measured_mse"])) * 1e6 for r in mine])
        if base is None:
            base = mse_m
        ratio = mse_m / base if base else math.nan
        lines.append(
            f"{name:<22}{paper_mse:>19.4g}{f'{mse_m:.4g} ± {mse_sd:.2g}':>22}"
            f"{paper_max:>19.0f}{f'{max_m:.3g} ± {max_sd:.2g}':>20}{ratio:>17.2f}"
            f"{measured:>20.4g}"
        )
    return "\n".join(lines)


def run_paper(
    seeds: int, duration_s: float, out_dir: Path, jobs: int = 0, first_seed: int = 1
) -> int:
    out_dir.mkdir(parents=True, exist_ok=True)
    todo = [
        Job(scheme, seed, duration_s, str(out_dir / f"{scheme}-seed{seed}.mcap"))
        for seed in range(first_seed, first_seed + seeds)
        for _, scheme, _, _ in SCHEMES
    ]
    workers = jobs or os.cpu_count() or 1
    print(
        f"rtctl paper: {len(todo)} runs ({seeds} seeds × 4 schemes, {duration_s:g} s each) "
        f"on {workers} workers, writing {out_dir}",
        flush=True,
    )
    t0 = time.perf_counter()
    runs: list[dict[str, object]] = []
    with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as pool:
        futures = [pool.submit(_run_job, job) for job in todo]
        for done, future in enumerate(as_completed(futures), 1):
            run = future.result()
            runs.append(run)
            print(
                f"  [{done}/{len(todo)}] {run['scheme']:<14} seed {run['seed']}: "
                f"mse {float(str(run['mse'])):.4g}  max {float(str(run['max_abs_error'])):.4g}"
                f"  ({float(str(run['wall_s'])):.1f} s)",
                flush=True,
            )
    runs.sort(key=lambda r: (str(r["scheme"]), int(str(r["seed"]))))
    table = format_table(runs)
    print()
    print(table)
    elapsed = time.perf_counter() - t0
    print(f"\n{len(todo)} runs in {elapsed:.0f} s; seeds {first_seed}..{first_seed + seeds - 1}")
    summary = {
        "command": " ".join(["rtctl", *sys.argv[1:]]) if sys.argv else "rtctl paper",
        "seeds": list(range(first_seed, first_seed + seeds)),
        "duration_s": duration_s,
        "paper": {s: {"mse": m * 1e-6, "max_abs_error": x * 1e-4} for _, s, m, x in SCHEMES},
        "runs": runs,
        "table": table.splitlines(),
    }
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    bad = [r for r in runs if r["stop_reason"] != "completed"]
    return 1 if bad else 0
