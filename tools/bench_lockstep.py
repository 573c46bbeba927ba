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
(RTCTL_INTERPRETED=1) side by side, each run a fresh process, alternating, logging off;
`--variant NAME=KEY=VALUE,...` (repeated) puts configurations side by side too, the first the
reference; `--json FILE` writes the figure for the docs (tools/render_docs.py):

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
from typing import Any

from rtctl.app.run import execute
from rtctl.config import load_config
from rtctl.core.stats import LoopStats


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

    def profiled(self: loop_module.ControlLoop, cycles: int) -> LoopStats:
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


def compare_builds(
    duration: float, repeats: int, variants: dict[str, list[str]], builds: list[str]
) -> dict[str, Any]:
    """Each variant (a name and its --set overrides) on each build, one fresh process a run,
    alternating, logging off: simulated seconds per wall second, medians of the repeats."""
    rates: dict[str, dict[str, list[float]]] = {b: {v: [] for v in variants} for b in builds}
    for _ in range(repeats):
        for build in builds:
            env = {**os.environ, "RTCTL_INTERPRETED": "1" if build == "interpreted" else "0"}
            for name, sets in variants.items():
                cmd = [sys.executable, __file__, "--one", "--duration", str(duration)]
                cmd += [f"--set={item}" for item in sets]
                done = subprocess.run(cmd, env=env, capture_output=True, text=True)
                if done.returncode:
                    sys.exit(f"{name} ({build}): {done.stderr.strip().splitlines()[-1]}")
                rates[build][name].append(json.loads(done.stdout)["off"])
    data = {
        "mode": "builds",
        "duration_s": duration,
        "repeats": repeats,
        "variants": {name: sets for name, sets in variants.items()},
        "rates": rates,
    }
    print(render(data))
    return data


def render(data: dict[str, Any]) -> str:
    """The figure as the docs show it (tools/render_docs.py)."""
    med = statistics.median
    if data["mode"] == "single":
        r = {k: med(v) for k, v in data["rates"].items()}
        return (
            f"paper scenario, lockstep, {data['duration_s']:g} s simulated, medians of "
            f"{data['repeats']} ({data['build']}):\n\n"
            "| | real-time factor | µs a cycle |\n|---|---|---|\n"
            f"| logging on, loop | {r['on_loop']:.1f}× | {1e3 / r['on_loop']:.0f} |\n"
            f"| logging on, end to end | {r['on_end']:.1f}× | {1e3 / r['on_end']:.0f} |\n"
            f"| logging off | {r['off']:.1f}× | {1e3 / r['off']:.0f} |\n"
            f"| floor (backend direct: no CAN) | {r['floor']:.1f}× | {1e3 / r['floor']:.0f} |\n"
            f"\nThe CAN path is {r['floor'] / r['off']:.2f}× slower than the floor."
        )
    names = list(data["variants"])
    builds = list(data["rates"])
    first = names[0]
    head = "| variant | " + " | ".join(f"{b}: × real time (µs a cycle)" for b in builds)
    head += " | " + " | ".join(f"{b}: × {first}" for b in builds) + " |"
    lines = [
        f"paper scenario, lockstep, logging off, {data['duration_s']:g} s simulated, each run "
        f"a fresh process, alternating; medians of {data['repeats']}:",
        "",
        head,
        "|" + "---|" * (1 + 2 * len(builds)),
    ]
    for name in names:
        cells = []
        for b in builds:
            rate = med(data["rates"][b][name])
            cells.append(f"{rate:.1f}× ({1e3 / rate:.1f})")
        for b in builds:
            cells.append(f"{med(data['rates'][b][name]) / med(data['rates'][b][first]):.2f}")
        sets = " ".join(data["variants"][name]) or "the default"
        lines.append(f"| {name} ({sets}) | " + " | ".join(cells) + " |")
    if "interpreted" in builds and len(builds) > 1:
        other = next(b for b in builds if b != "interpreted")
        rates = data["rates"]
        ratios = ", ".join(
            f"{name} {med(rates[other][name]) / med(rates['interpreted'][name]):.2f}×"
            for name in names
        )
        lines += ["", f"{other} / interpreted: {ratios}."]
    return "\n".join(lines)


def _variant(text: str) -> tuple[str, list[str]]:
    name, _, sets = text.partition("=")
    if not name:
        raise argparse.ArgumentTypeError(f"expected NAME=[KEY=VALUE,...], found {text!r}")
    return name, [item for item in sets.split(",") if item]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=20.0)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--profile", action="store_true")
    parser.add_argument("--compare", action="append", metavar="KEY=VALUE")
    parser.add_argument("--builds", action="store_true", help="compiled against interpreted")
    parser.add_argument(
        "--variant",
        action="append",
        type=_variant,
        metavar="NAME=KEY=VALUE[,KEY=VALUE]",
        help="with --builds: configurations side by side (the first is the reference)",
    )
    parser.add_argument("--json", metavar="FILE", help="write the figure for the docs")
    parser.add_argument("--one", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--set", action="append", default=[], help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.one:  # one run logging off, for --builds: its rate as JSON
        with tempfile.TemporaryDirectory() as tmp:
            rate = one(args.duration, False, Path(tmp) / "x.mcap", *args.set)[0]
            print(json.dumps({"off": rate}))
        return
    from rtctl import native
    from rtctl.app.provenance import write_figure

    if args.builds:
        compiled = bool(native.compiled_modules())
        builds = ["interpreted", "compiled"] if compiled else ["interpreted"]
        variants = dict(args.variant or [("default", [])])
        data = compare_builds(args.duration, args.repeats, variants, builds)
        if args.json:
            print(f"wrote {write_figure(args.json, 'tools/bench_lockstep.py', data)}")
        return
    if args.compare:
        compare(args.duration, args.repeats, args.compare)
        return
    rates: dict[str, list[float]] = {"on_loop": [], "on_end": [], "off": [], "floor": []}
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "bench.mcap"
        for _ in range(args.repeats):
            loop, end = one(args.duration, True, out)
            rates["on_loop"].append(loop)
            rates["on_end"].append(end)
            rates["off"].append(one(args.duration, False, out)[0])
            rates["floor"].append(one(args.duration, False, out, "backend=direct")[0])
    data = {
        "mode": "single",
        "duration_s": args.duration,
        "repeats": args.repeats,
        "build": native.describe(),
        "rates": rates,
    }
    print(render(data))
    if args.json:
        print(f"wrote {write_figure(args.json, 'tools/bench_lockstep.py', data)}")
    if args.profile:
        profile(args.duration)


if __name__ == "__main__":
    main()
