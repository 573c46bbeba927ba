"""Lockstep speed of the paper scenario: simulated seconds per wall second.

Runs with logging on, off, and the floor (backend direct: the loop against the plant, no CAN)
alternate, so both see the same machine load; the figures are
medians over the repeats. "loop" is the loop's own wall time; "end to end" adds the recorder
draining what was still in its rings when the loop ended (the recorder's start-up is not
counted: it overlaps nothing and is paid once per run).

    python tools/bench_lockstep.py [--duration 20] [--repeats 5] [--profile]
    python tools/bench_lockstep.py --compare encoder.velocity_source=model [--compare ...]

`--compare` instead runs the default and the default with the settings given, logging off,
alternating, and prints what the settings cost a cycle (e.g. an estimator's share).

`--builds` runs the hot path compiled (tools/build_native.py) and interpreted
(RTCTL_INTERPRETED=1) side by side, each run a fresh process, alternating, logging off:

    python tools/build_native.py && python tools/bench_lockstep.py --builds --repeats 5
"""

from __future__ import annotations

import argparse
import cProfile
import json
import os
import pstats
import statistics
import subprocess
import sys
import tempfile
from collections import defaultdict
from pathlib import Path

from rtctl.app.run import execute
from rtctl.config import load_config


def one(duration: float, record: bool, out: Path, *sets: str) -> tuple[float, float]:
    config = load_config(None, [f"duration_s={duration}", *sets])
    result = execute(config, out if record else None, record=record)
    sim = result.simulated_s
    return sim / result.wall_s, sim / (result.wall_s + result.drain_s)


def profile(duration: float) -> None:
    """Where the loop spends its time, by package (logging off; the loop only, not set-up)."""
    import rtctl.core.loop as loop_module

    config = load_config(None, [f"duration_s={duration}"])
    prof = cProfile.Profile()
    original = loop_module.ControlLoop.run

    def profiled(self: loop_module.ControlLoop, cycles: int) -> loop_module.LoopStats:
        prof.enable()
        try:
            return original(self, cycles)
        finally:
            prof.disable()

    loop_module.ControlLoop.run = profiled  # type: ignore[method-assign]
    try:
        execute(config, None, record=False)
    finally:
        loop_module.ControlLoop.run = original  # type: ignore[method-assign]
    stats = pstats.Stats(prof)
    by_owner: dict[str, float] = defaultdict(float)
    for (filename, _line, _name), (_cc, _nc, tottime, _ct, _callers) in stats.stats.items():  # type: ignore[attr-defined]
        if "/can/" in filename:
            owner = "python-can"
        elif "/queue.py" in filename or "/threading.py" in filename or "copy.py" in filename:
            owner = "python-can (stdlib it calls: queue, threading, copy)"
        elif filename == "~":
            owner = "Python built-ins (math, int and bytes, time)"
        elif "rtctl/protocol/codec.py codec" in filename:
            owner = "rtctl: protocol (generated codecs)"
        elif "/rtctl/" in filename:
            owner = "rtctl: " + Path(filename).stem
        elif "/sim/" in filename:
            owner = "sim: " + Path(filename).stem
        elif "/drivers/" in filename:
            owner = "drivers: " + Path(filename).stem
        else:
            owner = "other"
        by_owner[owner] += tottime
    total = sum(by_owner.values())
    print(f"\nprofile of {duration:g} s lockstep, logging off (cProfile inflates Python calls):")
    for owner, seconds in sorted(by_owner.items(), key=lambda kv: -kv[1]):
        print(f"  {owner:<55} {100 * seconds / total:5.1f} %")


def compare(duration: float, repeats: int, sets: list[str]) -> None:
    base, other = [], []
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "bench.mcap"
        for _ in range(repeats):
            base.append(1e3 / one(duration, False, out)[0])
            other.append(1e3 / one(duration, False, out, *sets)[0])
    med = statistics.median
    print(f"paper scenario, lockstep, logging off, {duration:g} s, median of {repeats}:")
    print(f"  default            : {med(base):6.2f} µs a cycle")
    print(f"  with {' '.join(sets)}: {med(other):6.2f} µs a cycle")
    diffs = [b - a for a, b in zip(base, other, strict=True)]
    print(f"  difference         : {med(diffs):+6.2f} µs a cycle (median of the paired runs)")


def compare_builds(duration: float, repeats: int) -> None:
    from rtctl import native

    if not native.compiled_modules():
        sys.exit("--builds: no compiled hot path here; run python tools/build_native.py first")
    rates: dict[str, list[float]] = {"interpreted": [], "compiled": []}
    for _ in range(repeats):
        for build in rates:
            env = {**os.environ, "RTCTL_INTERPRETED": "1" if build == "interpreted" else "0"}
            cmd = [sys.executable, __file__, "--one", "--duration", str(duration)]
            done = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
            rates[build].append(json.loads(done.stdout)["off"])
    med = statistics.median
    print(f"paper scenario, lockstep, logging off, {duration:g} s, median of {repeats}:")
    for build, values in rates.items():
        each = " / ".join(f"{v:.1f}" for v in values)
        print(
            f"  {build:<11}: {med(values):5.1f}x real time, {1e3 / med(values):5.1f} µs a cycle"
            f"  ({each})"
        )
    print(f"  compiled / interpreted: {med(rates['compiled']) / med(rates['interpreted']):.2f}x")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=20.0)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--profile", action="store_true")
    parser.add_argument("--compare", action="append", metavar="KEY=VALUE")
    parser.add_argument("--builds", action="store_true", help="compiled against interpreted")
    parser.add_argument("--one", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.one:  # one run logging off, for --builds: its rate as JSON
        with tempfile.TemporaryDirectory() as tmp:
            print(json.dumps({"off": one(args.duration, False, Path(tmp) / "x.mcap")[0]}))
        return
    if args.builds:
        compare_builds(args.duration, args.repeats)
        return
    if args.compare:
        compare(args.duration, args.repeats, args.compare)
        return
    on_loop, on_end, off_loop, floor = [], [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "bench.mcap"
        for _ in range(args.repeats):
            loop, end = one(args.duration, True, out)
            on_loop.append(loop)
            on_end.append(end)
            off_loop.append(one(args.duration, False, out)[0])
            floor.append(one(args.duration, False, out, "backend=direct")[0])
    med = statistics.median
    from rtctl import native

    print(f"paper scenario, lockstep, {args.duration:g} s simulated, median of {args.repeats}")
    print(f"({native.describe()}):")
    print(f"  logging on : {med(on_loop):5.1f}x real time (loop), {med(on_end):5.1f}x (end to end)")
    print(f"  logging off: {med(off_loop):5.1f}x real time")
    print(f"  floor      : {med(floor):5.1f}x real time (backend direct: no CAN, logging off)")
    print(f"  CAN path   : {med(floor) / med(off_loop):5.2f}x slower than the floor")
    print(
        f"  per cycle  : {1e3 / med(on_loop):.0f} µs with logging, "
        f"{1e3 / med(off_loop):.0f} µs without, {1e3 / med(floor):.0f} µs floor"
    )
    if args.profile:
        profile(args.duration)


if __name__ == "__main__":
    main()
