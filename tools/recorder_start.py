"""How long the recorder process takes to start and stop, by start method, side by side.

    python tools/recorder_start.py --runs 7

Each run opens a recorder on a fresh MCAP (the cycle and plant rings of a lockstep run),
waits until its file is open (Recorder.start) and closes it with nothing written. The
methods alternate run by run, so the host's noise falls on both alike. Printed per method:
the median start and stop in milliseconds, the first start apart (a fork server starts
once, then forks each recorder from itself).
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import statistics
import tempfile
import time
from pathlib import Path

from rtctl.telemetry import recorder

METHODS = ("spawn", "forkserver")


def _once(folder: Path, name: str, method: str) -> tuple[float, float]:
    rec = recorder.Recorder(
        folder / f"{name}.mcap",
        {"tool": "recorder_start"},
        cycle_capacity=4096,
        can_capacity=4096,
        with_plant=True,
        with_can=False,
        time_base_ns=0,
        start_method=method,
    )
    t0 = time.perf_counter()
    rec.start()
    started = time.perf_counter() - t0
    t0 = time.perf_counter()
    rec.close()
    return started, time.perf_counter() - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--runs", type=int, default=7, help="starts per method")
    args = parser.parse_args()
    methods = [m for m in METHODS if m in mp.get_all_start_methods()]
    times: dict[str, list[tuple[float, float]]] = {m: [] for m in methods}
    with tempfile.TemporaryDirectory() as tmp:
        for run in range(args.runs):
            for method in methods:
                times[method].append(_once(Path(tmp), f"{method}-{run}", method))
    used = recorder.process_context().get_start_method()
    print(f"recorder start and stop, {args.runs} runs per method; the recorder uses {used}")
    for method, pairs in times.items():
        first = pairs[0][0] * 1e3
        start = statistics.median(p[0] for p in pairs[1:]) * 1e3
        stop = statistics.median(p[1] for p in pairs) * 1e3
        print(
            f"  {method:10s} start {start:7.1f} ms (the first {first:.0f} ms), stop {stop:6.1f} ms"
        )


if __name__ == "__main__":
    main()
