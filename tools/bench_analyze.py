"""`rtctl analyze` of a long run against the time the run itself took, both as a user sees
them: each command in a fresh process, timed from start to exit.

Each round makes a lockstep run of the paper scenario (`rtctl run --duration D`) and then
analyzes its file, so the two share the machine's state of the moment; the figures are
medians over the rounds.

    python tools/bench_analyze.py [--duration 500] [--rounds 3]
    python tools/bench_analyze.py --also OLD.mcap   # analyze an older file too, in each round
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

RTCTL = [sys.executable, "-m", "rtctl.app.cli"]


def timed(argv: list[str]) -> tuple[float, int]:
    """Wall seconds and the child's own peak resident memory in MiB."""
    start = time.perf_counter()
    child = subprocess.Popen(argv, stdout=subprocess.DEVNULL)
    _, status, usage = os.wait4(child.pid, 0)
    wall = time.perf_counter() - start
    child.returncode = os.waitstatus_to_exitcode(status)
    if child.returncode:
        raise SystemExit(f"{' '.join(argv)} exited {child.returncode}")
    return wall, usage.ru_maxrss // 1024


def render(data: dict[str, Any]) -> str:
    """The figure as the docs show it (tools/render_docs.py)."""
    run_median = statistics.median(data["run_s"])
    analyze = statistics.median(data["analyze_s"])
    rounds = ", ".join(
        f"{a:.2f} s after {r:.1f} s ({m} MiB)"
        for r, a, m in zip(data["run_s"], data["analyze_s"], data["peak_mib"], strict=True)
    )
    return (
        f"`rtctl analyze` of a {data['duration_s']:g} s lockstep run of the paper scenario "
        f"({data['file_mb']:.0f} MB) takes {analyze:.2f} s, **{100 * analyze / run_median:.1f} %** "
        f"of the {run_median:.1f} s the run took (medians of {len(data['run_s'])} rounds, each "
        f"command a fresh process; rounds: {rounds})."
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=500.0)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--also", type=Path, help="another MCAP file to analyze each round")
    parser.add_argument("--json", metavar="FILE", help="write the figure for the docs")
    args = parser.parse_args()
    runs, analyses, others, peaks = [], [], [], []
    size = 0
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run.mcap"
        for k in range(args.rounds):
            out.unlink(missing_ok=True)
            run = ["run", "--duration", str(args.duration), "--out", str(out), "--control", "off"]
            run_s, _ = timed([*RTCTL, *run])
            analyze_s, peak = timed([*RTCTL, "analyze", str(out)])
            size = out.stat().st_size
            runs.append(run_s)
            analyses.append(analyze_s)
            peaks.append(peak)
            line = f"round {k + 1}: run {run_s:.2f} s, analyze {analyze_s:.2f} s ({peak} MiB)"
            if args.also:
                other_s, other_peak = timed([*RTCTL, "analyze", str(args.also)])
                others.append(other_s)
                line += f", analyze {args.also.name} {other_s:.2f} s ({other_peak} MiB)"
            print(line, flush=True)
    data = {
        "duration_s": args.duration,
        "run_s": runs,
        "analyze_s": analyses,
        "peak_mib": peaks,
        "file_mb": size / 1e6,
    }
    print(render(data))
    if others:
        print(f"analyze {args.also}: {statistics.median(others):.2f} s")
    if args.json:
        from rtctl.app.provenance import write_figure

        print(f"wrote {write_figure(args.json, 'tools/bench_analyze.py', data)}")


if __name__ == "__main__":
    main()
