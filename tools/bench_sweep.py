"""Sweep throughput: the same spec through `--jobs 1`, `--jobs N` and `--engine ray`,
one invocation after the other, repeated, so the host's noise falls on all three alike.

The spec is 8 PI gains × 8 seeds (64 runs, 10 s each, lockstep, MCAP off) unless `--spec`
names another. Each invocation is a fresh `rtctl sweep` process into a fresh folder, timed
from the sweep's own "N run ... s (R runs/s)" line (what a user sees). Printed per round and
as medians, with the ratios the issue asks for.

    python tools/bench_sweep.py [--rounds 3] [--jobs 2] [--spec SPEC.yaml]
    RTCTL_INTERPRETED=1 python tools/bench_sweep.py   # with a compiled build: the sources
"""

from __future__ import annotations

import argparse
import os
import re
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

SPEC = """
set: {duration_s: 10.0, log.can_frames: false}
grid:
  controller.kp: [2.0, 3.0, 4.0, 5.0, 6.0, 8.0, 10.0, 12.0]
seeds: 8
"""

RATE = re.compile(r"^(\d+) run, .* \(([\d.]+) runs/s\)$", re.MULTILINE)


def invoke(spec: Path, out: Path, extra: list[str]) -> float:
    cmd = [sys.executable, "-m", "rtctl", "sweep", str(spec), "--out", str(out), *extra]
    done = subprocess.run(cmd, capture_output=True, text=True, check=False)
    match = RATE.search(done.stdout)
    if done.returncode != 0 or match is None:
        sys.exit(f"{' '.join(cmd)} failed:\n{done.stdout[-2000:]}\n{done.stderr[-2000:]}")
    return float(match.group(2))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 2)
    parser.add_argument("--spec", type=Path)
    args = parser.parse_args()
    variants = {
        "local --jobs 1": ["--jobs", "1"],
        f"local --jobs {args.jobs}": ["--jobs", str(args.jobs)],
        f"ray --jobs {args.jobs}": ["--engine", "ray", "--jobs", str(args.jobs)],
    }
    from rtctl import native

    print(native.describe())  # RTCTL_INTERPRETED=1 passes to the sweeps, and so to their workers
    rates: dict[str, list[float]] = {name: [] for name in variants}
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        spec = args.spec or folder / "spec.yaml"
        if args.spec is None:
            spec.write_text(SPEC)
        for i in range(args.rounds):
            for name, extra in variants.items():
                rate = invoke(spec, folder / f"{i}-{list(variants).index(name)}", extra)
                rates[name].append(rate)
                print(f"round {i + 1}: {name:<16} {rate:.2f} runs/s", flush=True)
    medians = {name: statistics.median(values) for name, values in rates.items()}
    one, many, ray = medians.values()
    print()
    for name, values in rates.items():
        each = ", ".join(f"{v:.2f}" for v in values)
        print(f"{name:<16} median {medians[name]:.2f} runs/s  ({each})")
    print(f"local jobs {args.jobs} / jobs 1: {many / one:.2f}×   ray / local: {ray / many:.2f}×")


if __name__ == "__main__":
    main()
