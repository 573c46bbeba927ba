"""Velocity estimators on coarse and fine encoders, judged against the plant's true velocity.

For each encoder and each estimator at its default settings, over the paper scenario with
PI + LuGre at the paper's gains (lockstep, 1 kHz):
- the rms of the velocity estimate against the truth, and its lag (the shift that best lines
  the estimate up with the truth);
- the closed-loop tracking mse against the true velocity, and its ratio to ideal sensing
  (the drive reporting the true velocity) on the same seeds;
- the estimator's own cost a cycle (its update alone, timed over many calls).

    python tools/bench_estimators.py [--duration 100] [--seeds 2] [--jobs 2] [--figure PNG]
        [--json FILE]
"""

from __future__ import annotations

import argparse
import math
import statistics
import tempfile
import timeit
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from rtctl.app.run import execute
from rtctl.config import load_config
from rtctl.core.estimators import make_estimator
from rtctl.core.plant_model import plant_parameters
from rtctl.offline.analyze import plant_rows_at
from rtctl.telemetry import topics
from rtctl.telemetry.mcap_columns import numeric_columns, read_topic_bytes

ENCODERS = (4096, 65536, 286720)
SOURCES = ("device", "difference", "pll", "model")


def one(job: tuple[int, str, int, float, str]) -> dict[str, float | int | str]:
    counts, source, seed, duration, folder = job
    out = Path(folder) / f"{counts}-{source}-{seed}.mcap"
    config = load_config(
        None,
        [
            f"duration_s={duration}",
            f"encoder.counts_per_rev={counts}",
            f"encoder.velocity_source={source}",
            f"reference.seed={seed}",
            "log.can_frames=false",
        ],
    )
    result = execute(config, out)
    raw = read_topic_bytes(out, (topics.CONTROL, topics.PLANT))
    c = numeric_columns(raw[topics.CONTROL], ("t", "velocity", "status"))
    p = numeric_columns(raw[topics.PLANT], ("t", "velocity"))
    truth, estimate = p["velocity"][plant_rows_at(p["t"], c["t"])], c["velocity"]
    keep = c["t"] > 1.0  # past the start
    error = estimate[keep] - truth[keep]
    lags = range(0, 60)
    best = min(
        lags,
        key=lambda k: float(np.mean((estimate[keep][k:] - truth[keep][: error.size - k]) ** 2)),
    )
    out.unlink()
    return {
        "counts": counts,
        "source": source,
        "seed": seed,
        "true_mse": result.stats.true_mse,
        "measured_mse": result.stats.mse,
        "estimate_rms": float(np.sqrt(np.mean(error**2))),
        "lag_ms": best * config.period_s * 1e3,
        "stop": result.stats.stop_reason,
    }


def cost_us(source: str, counts: int) -> float:
    q = 2 * math.pi / counts
    est = make_estimator(source, None, q, 1e-3, plant_parameters(load_config(None).plant))
    if est is None:
        return 0.0
    est.reset(0, 0.0)
    state = {"k": 0}

    def step() -> None:
        state["k"] += 1
        est.update(state["k"] // 7, 1e-3, 0.01, 0.0)

    n = 100_000
    return min(timeit.repeat(step, number=n, repeat=5)) / n * 1e6


def figure(path: Path, duration: float) -> None:
    """Each estimate near a reversal of the reference, 4 096 counts, beside the true velocity
    of its own closed loop (each estimator changes the loop, so each run has its own truth)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sources = ("difference", "pll", "model")
    fig, axes = plt.subplots(len(sources), 1, figsize=(9, 7), sharex=True, sharey=True)
    centre = None
    with tempfile.TemporaryDirectory() as folder:
        for ax, source in zip(axes, sources, strict=True):
            out = Path(folder) / f"{source}.mcap"
            config = load_config(
                None,
                [
                    f"duration_s={duration}",
                    "encoder.counts_per_rev=4096",
                    f"encoder.velocity_source={source}",
                    "reference.seed=1",
                    "log.can_frames=false",
                ],
            )
            execute(config, out)
            raw = read_topic_bytes(out, (topics.CONTROL, topics.PLANT))
            c = numeric_columns(raw[topics.CONTROL], ("t", "velocity", "reference"))
            p = numeric_columns(raw[topics.PLANT], ("t", "velocity"))
            if centre is None:  # the same reversal in every panel (the reference is shared)
                flips = np.flatnonzero(np.diff(np.sign(c["reference"])) != 0)
                centre = float(c["t"][flips[len(flips) // 2]]) if flips.size else duration / 2
            cw = (c["t"] > centre - 1.5) & (c["t"] < centre + 1.5)
            pw = (p["t"] > centre - 1.5) & (p["t"] < centre + 1.5)
            ax.plot(c["t"][cw], c["velocity"][cw], lw=0.7, color="tab:blue", label="estimate")
            ax.plot(p["t"][pw], p["velocity"][pw], "k", lw=1.5, label="true velocity")
            ax.plot(c["t"][cw], c["reference"][cw], "k--", lw=1, label="reference")
            ax.set_title(f"estimator: {source}", fontsize=9, loc="left")
            ax.set_ylabel("rad/s")
    axes[0].set_ylim(-0.15, 0.15)
    axes[0].legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("t, s")
    fig.suptitle("4 096 counts/rev at 1 kHz near a reversal (PI + LuGre, paper scenario)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def render(data: dict[str, Any]) -> str:
    """The table as the docs show it (tools/render_docs.py)."""
    rows = data["rows"]
    lines = [
        f"paper scenario, PI + LuGre (P=4, I=16), 1 kHz, {data['duration_s']:g} s × "
        f"{data['seeds']} seeds; means over seeds; ideal = the drive reports the true "
        "velocity; µs/update is the estimator's update alone",
        "",
        "| counts/rev | estimator | estimate rms | lag ms | true mse | × ideal | measured mse "
        "| µs/update | stop |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for counts in ENCODERS:
        ideal = statistics.fmean(
            float(r["true_mse"]) for r in rows if r["counts"] == counts and r["source"] == "device"
        )
        for source in SOURCES:
            mine = [r for r in rows if r["counts"] == counts and r["source"] == source]
            true_mse = statistics.fmean(float(r["true_mse"]) for r in mine)
            stops = ", ".join(sorted({str(r["stop"])[:28] for r in mine}))
            lines.append(
                f"| {counts} | {'ideal' if source == 'device' else source} "
                f"| {statistics.fmean(float(r['estimate_rms']) for r in mine):.3g} "
                f"| {statistics.fmean(float(r['lag_ms']) for r in mine):.1f} "
                f"| {true_mse:.3g} | {true_mse / ideal:.2f} "
                f"| {statistics.fmean(float(r['measured_mse']) for r in mine):.3g} "
                f"| {data['cost_us'][f'{source}/{counts}']:.2f} | {stops} |"
            )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=100.0)
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--figure", type=Path)
    parser.add_argument("--json", metavar="FILE", help="write the table for the docs")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        jobs = [
            (counts, source, seed, args.duration, folder)
            for counts in ENCODERS
            for source in SOURCES
            for seed in range(1, args.seeds + 1)
        ]
        with ProcessPoolExecutor(args.jobs) as pool:
            rows = list(pool.map(one, jobs))
    data = {
        "duration_s": args.duration,
        "seeds": args.seeds,
        "rows": rows,
        "cost_us": {f"{s}/{c}": cost_us(s, c) for c in ENCODERS for s in SOURCES},
    }
    print(render(data))
    if args.json:
        from rtctl.app.provenance import write_figure

        print(f"wrote {write_figure(args.json, 'tools/bench_estimators.py', data)}")
    if args.figure:
        figure(args.figure, args.duration)
        print(f"\nwrote {args.figure}")


if __name__ == "__main__":
    main()
