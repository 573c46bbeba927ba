"""The paper scenario (Table II's four schemes, the same seeds) through the testbed protocol
and through the simulated CiA 402 drive, at the same sensing, with two steps between them that
attribute the difference: the testbed's command rounded to the CiA 402 drive's per mille
(`sim.amplifier.command_step`), then also applied from the next SYNC as a synchronous drive
applies its RPDO (`sim.amplifier.apply_at_sync`).

    python tools/compare_protocols.py [--seeds 4] [--duration 300] [--out runs/protocols]
                                      [--json docs/data/protocols.json]

Each variant is `rtctl paper --set ...` into its own folder (a run already there is not run
again). Reported per scheme: the true-velocity mse and max |error| (Table II's figures), the
max |error| after the first second (the start-up, where the drive's enable sequence differs,
left out; from the MCAP, the plant's true velocity against the reference), and the ratio of
each variant's mse to the testbed's, seed by seed (the same
reference noise) as a geometric mean.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

PER_MILLE_NM = 0.001  # rtctl's own EDS: rated 1000 mN·m, gear 1: one per mille at the load
VARIANTS: tuple[tuple[str, dict[str, Any]], ...] = (
    ("testbed", {}),
    ("testbed, per mille", {"sim.amplifier.command_step": PER_MILLE_NM}),
    (
        "testbed, per mille, at next SYNC",
        {"sim.amplifier.command_step": PER_MILLE_NM, "sim.amplifier.apply_at_sync": True},
    ),
    ("cia402", {"protocol": "cia402"}),
)
SETTLED_S = 1.0


def _max_after(mcap: str, t0: float) -> float:
    from rtctl.telemetry import topics
    from rtctl.telemetry.mcap_columns import numeric_columns, read_topic_bytes

    raw = read_topic_bytes(mcap, (topics.CONTROL, topics.PLANT), t0)
    control = numeric_columns(raw[topics.CONTROL], ("t", "reference"))
    plant = numeric_columns(raw[topics.PLANT], ("t", "velocity"))
    # the plant's row of a SYNC and the control row of its cycle share the lockstep time
    at = np.searchsorted(plant["t"], control["t"])
    ok = (at < plant["t"].size) & (plant["t"][np.minimum(at, plant["t"].size - 1)] == control["t"])
    if not ok.any():
        return math.nan
    error = control["reference"][ok] - plant["velocity"][at[ok]]
    return float(np.max(np.abs(error)))


def _geomean(values: list[float]) -> float:
    return math.exp(statistics.fmean(math.log(v) for v in values)) if values else math.nan


def measure(seeds: int, duration: float, out: Path, jobs: int) -> dict[str, Any]:
    from rtctl.app.paper import SCHEMES, run_paper

    variants = []
    for name, sets in VARIANTS:
        folder = out / name.replace(", ", "-").replace(" ", "-")
        code = run_paper(seeds, duration, folder, jobs=jobs, sets=sets)
        summary = json.loads((folder / "summary.json").read_text())
        runs = []
        for r in summary["runs"]:
            settled = _max_after(str(r["mcap"]), SETTLED_S) if r.get("mcap") else math.nan
            runs.append(
                {
                    "scheme": r["scheme"],
                    "seed": r["seed"],
                    "mse": r["mse"],
                    "max_abs_error": r["max_abs_error"],
                    "settled_max_abs_error": settled,
                    "stop_reason": r["stop_reason"],
                }
            )
        variants.append({"name": name, "set": sets, "exit": code, "runs": runs})
    return {
        "seeds": seeds,
        "duration_s": duration,
        "schemes": [[label, scheme] for label, scheme, _, _ in SCHEMES],
        "variants": variants,
    }


def render(data: dict[str, Any]) -> str:
    """The comparison as the docs show it (tools/render_docs.py)."""
    variants = data["variants"]
    base = {(r["scheme"], r["seed"]): r for r in variants[0]["runs"]}
    names = [v["name"] for v in variants]
    head = "| scheme | figure | " + " | ".join(names) + " |"
    lines = [head, "|---|---|" + "---|" * len(names)]
    for label, scheme in data["schemes"]:
        for figure, key, scale in (
            ("mse ×1e-6", "mse", 1e6),
            ("max ×1e-4", "max_abs_error", 1e4),
            (f"max after {SETTLED_S:g} s ×1e-4", "settled_max_abs_error", 1e4),
        ):
            cells = []
            for v in variants:
                values = [float(r[key]) * scale for r in v["runs"] if r["scheme"] == scheme]
                cells.append(f"{statistics.fmean(values):.4g}" if values else "–")
            lines.append(f"| {label} | {figure} | " + " | ".join(cells) + " |")
        ratios = []
        for v in variants:
            paired = [
                float(r["mse"]) / float(base[(scheme, r["seed"])]["mse"])
                for r in v["runs"]
                if r["scheme"] == scheme and (scheme, r["seed"]) in base
            ]
            ratios.append(f"{_geomean(paired):.4f}")
        lines.append(f"| {label} | mse / testbed's | " + " | ".join(ratios) + " |")
    orders = []
    for v in variants:
        means = {
            scheme: statistics.fmean(float(r["mse"]) for r in v["runs"] if r["scheme"] == scheme)
            for _, scheme in data["schemes"]
        }
        orders.append(f"{v['name']}: {' < '.join(sorted(means, key=means.__getitem__))}")
    stops = {r["stop_reason"] for v in variants for r in v["runs"]}
    return (
        f"Seeds 1–{data['seeds']}, {data['duration_s']:g} s each, 1 kHz, lockstep, the drive "
        "reporting the true velocity at 2^20 counts/rev; means over seeds, against the true "
        "velocity:\n\n"
        + "\n".join(lines)
        + "\n\nTable II's ordering by mse, per variant:\n\n"
        + "\n".join(f"- {o}" for o in orders)
        + f"\n\nEvery run's stop: {', '.join(sorted(stops))}."
    )


def main() -> None:
    from rtctl.app.provenance import write_figure

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=4)
    parser.add_argument("--duration", type=float, default=300.0)
    parser.add_argument("--jobs", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("runs/protocols"))
    parser.add_argument("--json", type=Path, help="write the figure for the docs")
    args = parser.parse_args()
    data = measure(args.seeds, args.duration, args.out, args.jobs)
    print()
    print(render(data))
    if args.json:
        print(f"wrote {write_figure(args.json, 'tools/compare_protocols.py', data)}")


if __name__ == "__main__":
    main()
