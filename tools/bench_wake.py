"""Wake latency of the two real-time runs a user makes, each right after cyclictest at the
same settings, round by round (the host changes by the minute; a ratio is only fair within a
round):

- plain: `rtctl run --set clock=realtime` (no real-time option) against cyclictest without
  a priority;
- rig: `rtctl run --config config/rig.yaml --set backend=sim --set can.interface=virtual`
  (its SCHED_FIFO 80 on CPU 1, mlockall, gc freeze, spin window) against
  `cyclictest -m -p 80 -a 1`.

    python tools/bench_wake.py [--seconds 15] [--rounds 3] [--only plain|rig]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
from pathlib import Path

from rtctl.app.bench import _percentiles, cyclictest
from rtctl.app.run import execute
from rtctl.config import load_config

RIG = Path(__file__).resolve().parent.parent / "config" / "rig.yaml"


def rtctl_wake(kind: str, seconds: float, out: Path) -> tuple[dict[str, float], int, str]:
    """p50/p99 wake latency of one run, its overruns and how it stopped."""
    if kind == "rig":
        config = load_config(
            [RIG], ["backend=sim", "can.interface=virtual", f"duration_s={seconds}"]
        )
    else:
        config = load_config(None, ["clock=realtime", f"duration_s={seconds}"])
    result = execute(config, out)
    return _percentiles(result.stats.wake_latency), result.stats.overruns, result.stats.stop_reason


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=15.0)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--only", choices=("plain", "rig"))
    args = parser.parse_args()
    kinds = [args.only] if args.only else ["plain", "rig"]
    ratios: dict[str, list[float]] = {kind: [] for kind in kinds}
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(args.rounds):
            for kind in kinds:
                reference = cyclictest(
                    args.seconds, 80 if kind == "rig" else 0, 1 if kind == "rig" else None
                )
                if reference is None:
                    raise SystemExit("cyclictest not installed: apt-get install rt-tests")
                wake, overruns, stop = rtctl_wake(kind, args.seconds, Path(tmp) / f"{kind}{k}.mcap")
                ratio = wake["p99"] / reference["p99"]
                ratios[kind].append(ratio)
                print(
                    f"round {k + 1}, {kind:<5}: cyclictest p50 {reference['p50']:.0f} / p99 "
                    f"{reference['p99']:.0f} µs ({reference['late_by_a_period']:.0f} wakes a "
                    f"period late); rtctl p50 {wake['p50']:.0f} / p99 {wake['p99']:.0f} µs, "
                    f"ratio {ratio:.2f}, {overruns} overruns, {stop}",
                    flush=True,
                )
    for kind, values in ratios.items():
        print(
            f"{kind}: rtctl p99 / cyclictest p99, median of {len(values)} rounds: "
            f"{statistics.median(values):.2f} (max {max(values):.2f})"
        )


if __name__ == "__main__":
    main()
