"""`rtctl paper`: the paper's Table II through the full CAN stack, over several seeds.

One mechanism with `rtctl sweep`: the runs are the spec config/paper.yaml (its grid varies
the scheme's config file), this module only sets the seeds and duration and formats the
rows as Table II. The four schemes of one seed share the reference noise (a paired
comparison); runs are spread over worker processes, one per core by default.
"""

from __future__ import annotations

import json
import math
import os
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import yaml

from rtctl.app.provenance import write_figure
from rtctl.config.shipped import config_dir

# (name, config file, the paper's mse ×1e-6, the paper's max |error| ×1e-4)
SCHEMES = (
    ("PI, no friction", "pi-nofriction", 1.7187, 47.0),
    ("PI, with friction", "pi-friction", 101.42, 543.0),
    ("PI + LuGre observer", "pi-lugre", 1.3738, 47.0),
    ("PI + GMS observer", "pi-gms", 1.6553, 50.0),
)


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


def _scheme_row(row: dict[str, object]) -> dict[str, object]:
    """A sweep row in Table II's terms."""
    return {
        "scheme": Path(str(row["base"])).stem,
        "seed": row["reference.seed"],
        # Against the plant's true velocity (the headline), and as the controller measured it.
        "mse": row["true_mse"],
        "max_abs_error": row["max_abs_true_error"],
        "measured_mse": row["mse"],
        "measured_max_abs_error": row["max_abs_error"],
        "cycles": row["cycles"],
        "stop_reason": row["stop_reason"],
        "lost_feedback": row["lost_feedback"],
        "wall_s": row["wall_s"],
        "mcap": row["mcap"],
        "run_id": row["run_id"],
    }


def render(data: dict[str, Any]) -> str:
    """Table II as the docs show it (tools/render_docs.py)."""
    runs = data["runs"]
    ratio = (
        _mean_sd([float(r["mse"]) for r in runs if r["scheme"] == "pi-friction"])[0]
        / (_mean_sd([float(r["mse"]) for r in runs if r["scheme"] == "pi-nofriction"])[0])
    )
    seeds = data["seeds"]
    return (
        f"Seeds {seeds[0]}–{seeds[-1]}, {data['duration_s']:g} s each, 1 kHz, lockstep, "
        "through the full CAN stack; mean ± sd over seeds, against the plant's true velocity "
        f"(the measured mse beside it){data.get('sets_text', '')}:\n\n"
        f"```\n{format_table(runs)}\n```\n\n"
        f"Friction makes plain PI {ratio:.0f}× worse in mse (the paper: 59×)."
    )


def run_paper(
    seeds: int,
    duration_s: float,
    out_dir: Path,
    jobs: int = 0,
    first_seed: int = 1,
    figure: Path | None = None,
    sets: dict[str, Any] | None = None,
) -> int:
    """The spec config/paper.yaml, with these seeds and this duration, through `rtctl sweep`
    (results.parquet and the MCAPs under `out_dir`; runs already in its table are not run
    again), then Table II from its rows. `sets`: dotted keys to values for every run (the
    protocol, the sensing), beside the scheme's own."""
    from rtctl.app.sweep import plan_spec, sweep
    from rtctl.app.sweep_engines import LocalEngine

    spec = yaml.safe_load((config_dir() / "paper.yaml").read_text(encoding="utf-8"))
    spec["seeds"] = list(range(first_seed, first_seed + seeds))
    spec["set"] = {**(spec.get("set") or {}), **(sets or {}), "duration_s": duration_s}
    planned = plan_spec(spec, config_dir())
    workers = jobs or os.cpu_count() or 1
    print(
        f"rtctl paper: {len(planned)} runs ({seeds} seeds × 4 schemes, {duration_s:g} s each) "
        f"on {workers} workers, writing {out_dir}",
        flush=True,
    )
    t0 = time.perf_counter()

    def progress(row: dict[str, object], done: int, total: int) -> None:
        if row.get("status") != "ok":
            print(f"  [{done}/{total}] failed: {row.get('error')}", flush=True)
            return
        r = _scheme_row(row)
        print(
            f"  [{done}/{total}] {r['scheme']:<14} seed {r['seed']}: "
            f"mse {float(str(r['mse'])):.4g}  max {float(str(r['max_abs_error'])):.4g}"
            f"  ({float(str(r['wall_s'])):.1f} s)",
            flush=True,
        )

    outcome = sweep(planned, out_dir, LocalEngine(workers), resume=True, on_row=progress)
    wanted = {p.run_id for p in planned}
    runs = [_scheme_row(r) for r in outcome.rows if r["run_id"] in wanted and r["status"] == "ok"]
    runs.sort(key=lambda r: (str(r["scheme"]), int(str(r["seed"]))))
    table = format_table(runs)
    print()
    print(table)
    elapsed = time.perf_counter() - t0
    print(
        f"\n{outcome.ran} runs in {elapsed:.0f} s ({outcome.skipped} already in "
        f"{out_dir / 'results.parquet'}); seeds {first_seed}..{first_seed + seeds - 1}"
    )
    summary = {
        "command": " ".join(["rtctl", *sys.argv[1:]]) if sys.argv else "rtctl paper",
        "seeds": list(range(first_seed, first_seed + seeds)),
        "duration_s": duration_s,
        "set": sets or {},
        "paper": {s: {"mse": m * 1e-6, "max_abs_error": x * 1e-4} for _, s, m, x in SCHEMES},
        "runs": runs,
        "table": table.splitlines(),
    }
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    if figure is not None:
        data = {"seeds": summary["seeds"], "duration_s": duration_s, "runs": runs}
        if sets:
            data["sets_text"] = ", with " + ", ".join(f"{k} = {v}" for k, v in sets.items())
        print(f"wrote {write_figure(figure, 'rtctl.app.paper', data)}")
    bad = [r for r in runs if r["stop_reason"] != "completed"]
    return 1 if bad or outcome.failed or len(runs) != len(planned) else 0
