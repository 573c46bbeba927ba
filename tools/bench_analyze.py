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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=500.0)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--also", type=Path, help="another MCAP file to analyze each round")
    args = parser.parse_args()
    runs, analyses, others = [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run.mcap"
        for k in range(args.rounds):
            out.unlink(missing_ok=True)
            run = ["run", "--duration", str(args.duration), "--out", str(out), "--control", "off"]
            run_s, _ = timed([*RTCTL, *run])
            analyze_s, peak = timed([*RTCTL, "analyze", str(out)])
            runs.append(run_s)
            analyses.append(analyze_s)
            line = f"round {k + 1}: run {run_s:.2f} s, analyze {analyze_s:.2f} s ({peak} MiB)"
            if args.also:
                other_s, other_peak = timed([*RTCTL, "analyze", str(args.also)])
                others.append(other_s)
                line += f", analyze {args.also.name} {other_s:.2f} s ({other_peak} MiB)"
            print(line, flush=True)
    run_median, analyze = statistics.median(runs), statistics.median(analyses)
    print(
        f"{args.duration:g} s lockstep run: {run_median:.2f} s; analyze: {analyze:.2f} s "
        f"= {100 * analyze / run_median:.1f} % of the run (medians of {args.rounds})"
    )
    if others:
        print(f"analyze {args.also}: {statistics.median(others):.2f} s")


if __name__ == "__main__":
    main()
