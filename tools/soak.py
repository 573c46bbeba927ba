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
    injected = asdict(device.faults.counts)
    link = result.link
    print(result.summary())
    print(result.timing())
    print(f"faults injected: {injected}")
    print(
        f"driver rejected: stale {link.stale_frames}, duplicate {link.duplicate_frames}, "
        f"malformed {link.malformed_frames}, error frames {link.error_frames}; "
        f"lost feedback cycles {result.stats.lost_feedback}"
    )
    print(f"unsafe commands: {device.counters.unsafe_commands}")
    raise SystemExit(0 if device.counters.unsafe_commands == 0 else 1)


if __name__ == "__main__":
    main()
