"""Soak: the real-time loop on the simulated rig with random faults within tolerance, and
optionally `stress-ng` loading the other core. Not run by CI.

    python tools/soak.py [--minutes 10] [--stress] [--set KEY=VALUE ...]

It ends with the counts that matter: cycles, overruns, faults injected and ridden through,
and unsafe commands (a non-zero command reaching an amplifier that was not enabled), which
must be zero.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import tempfile
from dataclasses import asdict
from pathlib import Path
from typing import Any

from rtctl.app.run import execute
from rtctl.config import load_config
from sim.rig_device import SimRigDevice

FAULTS = [
    "sim.faults.seed=7",
    "sim.faults.drop_feedback=0.005",
    "sim.faults.delay_feedback=0.002",
    "sim.faults.duplicate_feedback=0.002",
    "sim.faults.corrupt_feedback=0.002",
    "sim.faults.error_frames=0.002",
]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--stress", action="store_true", help="stress-ng on the other core")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--json", metavar="FILE", help="write the figure for the docs")
    args = parser.parse_args()
    config = load_config(
        None, ["clock=realtime", f"duration_s={60 * args.minutes}", *FAULTS, *args.set]
    )
    stress = None
    if args.stress:
        if shutil.which("stress-ng") is None:
            raise SystemExit("soak: stress-ng is not installed (apt-get install stress-ng)")
        other = str((os.cpu_count() or 2) - 1)
        stress = subprocess.Popen(
            [
                "taskset",
                "-c",
                other,
                "stress-ng",
                "--cpu",
                "1",
                "--timeout",
                f"{int(60 * args.minutes) + 30}s",
                "--quiet",
            ]
        )
    try:
        with tempfile.TemporaryDirectory() as tmp:
            result = execute(config, Path(tmp) / "soak.mcap")
    finally:
        if stress is not None:
            stress.terminate()
            stress.wait()
    device = result.extras["device"]
    assert isinstance(device, SimRigDevice)
    link = result.link
    data = {
        "minutes": args.minutes,
        "stress": args.stress,
        "sets": args.set,
        "cycles": result.stats.cycles,
        "overruns": result.stats.overruns,
        "lost_feedback": result.stats.lost_feedback,
        "stop": result.stats.stop_reason,
        "injected": asdict(device.faults.counts),
        "rejected": {
            "stale": link.stale_frames,
            "duplicate": link.duplicate_frames,
            "malformed": link.malformed_frames,
            "error_frames": link.error_frames,
        },
        "unsafe_commands": device.counters.unsafe_commands,
        "summary": result.summary(),
    }
    print(result.timing())
    print(render(data))
    if args.json:
        from rtctl.app.provenance import write_figure

        print(f"wrote {write_figure(args.json, 'tools/soak.py', data)}")
    raise SystemExit(0 if device.counters.unsafe_commands == 0 else 1)


def render(data: dict[str, Any]) -> str:
    """The soak as the docs show it (tools/render_docs.py)."""
    injected = ", ".join(f"{v} {k.replace('_', ' ')}" for k, v in data["injected"].items() if v)
    rejected = ", ".join(f"{v} {k.replace('_', ' ')}" for k, v in data["rejected"].items())
    sets = " ".join(f"--set {item}" for item in data["sets"])
    return (
        f"{data['minutes']:g} minutes in real time, random faults within tolerance"
        + (", stress-ng on the other core" if data["stress"] else "")
        + (f", `{sets}`" if sets else "")
        + f": {data['cycles']} cycles, {data['overruns']} overruns, {data['lost_feedback']} "
        f"cycles of lost feedback; injected: {injected}; rejected by the driver: {rejected}; "
        f"**{data['unsafe_commands']} unsafe commands**; stop: {data['stop']}."
    )


if __name__ == "__main__":
    main()
