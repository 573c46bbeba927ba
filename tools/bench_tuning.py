"""Live tuning under real time: how soon a change sent with `rtctl tune` takes effect, and
what a stream of changes costs the loop.

The simulated rig config (config/rig.yaml: real-time settings on, backend sim, virtual bus)
runs for `--seconds` at 1 kHz, in pairs side by side: one run left alone, one run that a
client process sends `--changes` sets of two keys to (controller.kp and controller.ki), as
fast as the socket answers. Printed per pair and as medians:
- the delay of each change: the cycle its /params record names, against the cycle in which
  the socket received it (received_t on the loop's clock);
- the loop's compute p99 with and without the changes, and their ratio;
- overruns in each run, and those in the cycles a change was applied in;
- whether every change arrived, in order, each pair in one cycle.

    python tools/bench_tuning.py [--seconds 10] [--changes 1000] [--pairs 3]
"""

from __future__ import annotations

import argparse
import math
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from rtctl.app.run import execute
from rtctl.config import load_config
from rtctl.config.shipped import config_dir
from rtctl.telemetry import topics
from rtctl.telemetry.mcap_columns import numeric_columns, read_topic_bytes
from rtctl.telemetry.mcap_format import read_topic

CLIENT = """
import sys, time
from pathlib import Path
from rtctl.app.control import ControlClient
path, n = Path(sys.argv[1]), int(sys.argv[2])
while not path.exists():
    time.sleep(0.01)
time.sleep(1.0)  # past the start: the amplifier enabled, the loop in its stride
with ControlClient(path) as c:
    for i in range(n):
        reply = c.send({"controller.kp": 0.4 + (i % 2) * 0.01, "controller.ki": 40.0 + i * 1e-3})
        if not reply["ok"]:
            sys.exit(f"refused: {reply}")
"""


def one_run(folder: Path, name: str, seconds: float, changes: int) -> dict[str, float]:
    config = load_config(
        config_dir() / "rig.yaml",
        ["backend=sim", "can.interface=virtual", f"duration_s={seconds}", "log.can_frames=false"],
    )
    out = folder / f"{name}.mcap"
    control = folder / f"{name}.sock"
    client = None
    if changes:
        client = subprocess.Popen([sys.executable, "-c", CLIENT, str(control), str(changes)])
    result = execute(config, out, control=control)
    if client is not None:
        client.wait(timeout=60)
    stats = result.stats
    row = {
        "compute_p99_us": stats.compute.percentile(99),
        "overruns": float(stats.overruns),
        "cycles": float(stats.cycles),
        "stop_ok": float(stats.stop_reason == "completed"),
    }
    if not changes:
        return row
    params = read_topic(out, topics.PARAMS)
    period = config.period_s
    delays = np.array(
        [p["cycle"] - math.floor(p["received_t"] / period) for p in params[::2]], dtype=float
    )
    whole = all(
        params[2 * i]["cycle"] == params[2 * i + 1]["cycle"]
        and params[2 * i]["new"] == 0.4 + (i % 2) * 0.01
        and params[2 * i + 1]["new"] == 40.0 + i * 1e-3
        for i in range(len(params) // 2)
    )
    raw = read_topic_bytes(out, (topics.TIMING,))
    timing = numeric_columns(raw[topics.TIMING], ("cycle", "overrun"))
    overran = set(timing["cycle"][timing["overrun"] != 0].astype(int).tolist())
    applied_cycles = {p["cycle"] for p in params}
    row.update(
        {
            "applied": float(len(params) // 2),
            "in_order_and_whole": float(whole and len(params) == 2 * changes),
            "delay_max_cycles": float(delays.max()),
            "delay_p99_cycles": float(np.percentile(delays, 99)),
            "within_2_cycles": float(np.mean(delays <= 2)),
            "overruns_in_change_cycles": float(len(applied_cycles & overran)),
        }
    )
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--changes", type=int, default=1000)
    parser.add_argument("--pairs", type=int, default=3)
    parser.add_argument("--json", metavar="FILE", help="write the figure for the docs")
    args = parser.parse_args()
    quiet, busy = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(args.pairs):
            quiet.append(one_run(Path(tmp), f"quiet{k}", args.seconds, 0))
            busy.append(one_run(Path(tmp), f"busy{k}", args.seconds, args.changes))
            q, b = quiet[-1], busy[-1]
            print(
                f"pair {k + 1}: compute p99 {q['compute_p99_us']:.0f} µs alone, "
                f"{b['compute_p99_us']:.0f} µs with changes "
                f"({b['compute_p99_us'] / q['compute_p99_us']:.3f}x); applied "
                f"{b['applied']:.0f}/{args.changes}, in order and whole: "
                f"{bool(b['in_order_and_whole'])}; delay max {b['delay_max_cycles']:.0f}, "
                f"p99 {b['delay_p99_cycles']:.0f} cycles, {100 * b['within_2_cycles']:.1f} % "
                f"within 2; overruns {q['overruns']:.0f} alone, {b['overruns']:.0f} with "
                f"changes ({b['overruns_in_change_cycles']:.0f} in a cycle that applied one)",
                flush=True,
            )
            time.sleep(0.5)

    data = {"seconds": args.seconds, "changes": args.changes, "quiet": quiet, "busy": busy}
    print(render(data))
    if args.json:
        from rtctl.app.provenance import write_figure

        print(f"wrote {write_figure(args.json, 'tools/bench_tuning.py', data)}")


def render(data: dict[str, Any]) -> str:
    """The figure as the docs show it (tools/render_docs.py)."""
    quiet, busy = data["quiet"], data["busy"]

    def median(rows: list[dict[str, float]], key: str) -> float:
        return statistics.median(r[key] for r in rows)

    ratio = statistics.median(
        b["compute_p99_us"] / q["compute_p99_us"] for q, b in zip(quiet, busy, strict=True)
    )
    applied = min(b["applied"] for b in busy)
    whole = all(b["in_order_and_whole"] for b in busy)
    return (
        f"Medians over {len(busy)} pairs of {data['seconds']:g} s real-time runs of the rig "
        f"config, simulated (one left alone, one sent {data['changes']} two-key sets as fast "
        f"as the socket answers): {applied:.0f} of {data['changes']} applied at least, "
        f"{'in order and whole' if whole else 'NOT all in order and whole'}; "
        f"**{100 * median(busy, 'within_2_cycles'):.1f} % within 2 cycles** of their arrival "
        f"(max {median(busy, 'delay_max_cycles'):.0f}); compute p99 "
        f"{median(quiet, 'compute_p99_us'):.0f} µs alone and {median(busy, 'compute_p99_us'):.0f}"
        f" µs with the changes (median ratio {ratio:.2f}); overruns "
        f"{median(quiet, 'overruns'):.0f} alone, {median(busy, 'overruns'):.0f} with changes."
    )


if __name__ == "__main__":
    main()
