"""Wake latency of the two real-time runs a user makes, each right after cyclictest at the
same settings, round by round (the host changes by the minute; a ratio is only fair within a
round):

- plain: `rtctl run --set clock=realtime` (no real-time option) against cyclictest without
  a priority;
- rig: `rtctl run --config config/rig.yaml --set backend=sim --set can.interface=virtual`
  (its SCHED_FIFO 80 on CPU 1, mlockall, gc freeze, spin window) against
  `cyclictest -m -p 80 -a 1`.

    python tools/bench_wake.py [--seconds 15] [--rounds 3] [--only plain|rig]
        [--config FILE]... [--set K=V]... [--json FILE]

`--config` layers files on rig.yaml for the rig run (config/rig-cia402.yaml: the rig on a
CiA 402 drive).
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
from pathlib import Path
from typing import Any

from rtctl.app.bench import _percentiles, cyclictest
from rtctl.app.run import execute
from rtctl.config import load_config

RIG = Path(__file__).resolve().parent.parent / "config" / "rig.yaml"


def rtctl_wake(
    kind: str, seconds: float, out: Path, sets: list[str], layers: tuple[str, ...] = ()
) -> dict[str, Any]:
    """One run's wake latency and SYNC-to-feedback percentiles, overruns and stop."""
    if kind == "rig":
        config = load_config(
            [RIG, *layers], ["backend=sim", "can.interface=virtual", f"duration_s={seconds}", *sets]
        )
    else:
        config = load_config(None, ["clock=realtime", f"duration_s={seconds}", *sets])
    result = execute(config, out)
    s = result.stats
    return {
        "wake": _percentiles(s.wake_latency),
        "sync_to_feedback": _percentiles(s.sync_to_feedback),
        "overruns": s.overruns,
        "cycles": s.cycles,
        "stop": s.stop_reason,
        "protocol": config.protocol,
    }


def render(data: dict[str, Any]) -> str:
    """The rounds as the docs show them (tools/render_docs.py)."""
    sets = " ".join(
        [f"--config {item}" for item in data.get("configs", [])]
        + [f"--set {item}" for item in data["sets"]]
    )
    lines = [
        f"{data['seconds']:g} s a run, each right after cyclictest at the same settings"
        + (f"; every run with `{sets}`" if sets else "")
        + ":",
        "",
        "| round | run | cyclictest p50 / p99 µs (wakes a period late) | rtctl p50 / p99 µs "
        "| ratio of p99s | SYNC to the last answer p99 µs | overruns | stop |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in data["rounds"]:
        ref, mine = r["cyclictest"], r["rtctl"]
        protocol = mine.get("protocol", "testbed")
        run = r["kind"] + (f" ({protocol})" if protocol != "testbed" else "")
        lines.append(
            f"| {r['round']} | {run} | {ref['p50']:.0f} / {ref['p99']:.0f} "
            f"({ref['late_by_a_period']:.0f}) | {mine['wake']['p50']:.0f} / "
            f"{mine['wake']['p99']:.0f} | {mine['wake']['p99'] / ref['p99']:.2f} "
            f"| {mine['sync_to_feedback']['p99']:.0f} | {mine['overruns']} | {mine['stop']} |"
        )
    for kind in dict.fromkeys(r["kind"] for r in data["rounds"]):
        ratios = [
            r["rtctl"]["wake"]["p99"] / r["cyclictest"]["p99"]
            for r in data["rounds"]
            if r["kind"] == kind
        ]
        lines.append(
            f"\n{kind}: rtctl p99 / cyclictest p99, median of {len(ratios)} rounds "
            f"{statistics.median(ratios):.2f} (max {max(ratios):.2f})."
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=15.0)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--only", choices=("plain", "rig"))
    parser.add_argument("--config", action="append", default=[], metavar="FILE")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--json", metavar="FILE", help="write the figure for the docs")
    args = parser.parse_args()
    kinds = [args.only] if args.only else ["plain", "rig"]
    rounds = []
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(args.rounds):
            for kind in kinds:
                reference = cyclictest(
                    args.seconds, 80 if kind == "rig" else 0, 1 if kind == "rig" else None
                )
                if reference is None:
                    raise SystemExit("cyclictest not installed: apt-get install rt-tests")
                out = Path(tmp) / f"{kind}{k}.mcap"
                mine = rtctl_wake(kind, args.seconds, out, args.set, tuple(args.config))
                rounds.append(
                    {"round": k + 1, "kind": kind, "cyclictest": reference, "rtctl": mine}
                )
                print(
                    f"round {k + 1}, {kind:<5}: cyclictest p99 {reference['p99']:.0f} µs; "
                    f"rtctl p99 {mine['wake']['p99']:.0f} µs, {mine['overruns']} overruns, "
                    f"{mine['stop']}",
                    flush=True,
                )
    data = {"seconds": args.seconds, "sets": args.set, "configs": args.config, "rounds": rounds}
    print(render(data))
    if args.json:
        from rtctl.app.provenance import write_figure

        print(f"wrote {write_figure(args.json, 'tools/bench_wake.py', data)}")


if __name__ == "__main__":
    main()
