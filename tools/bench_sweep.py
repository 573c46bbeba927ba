"""Sweep throughput: the same spec through `--jobs 1`, `--jobs N`, `--engine ray` (a local
cluster of the sweep's own) and `--engine ray --address` (joining a cluster that is already
up), one invocation after the other, repeated, so the host's noise falls on all alike.

The spec is 8 PI gains × 8 seeds (64 runs, 10 s each, lockstep, MCAP off) unless `--spec`
names another. Each invocation is a fresh `rtctl sweep` process into a fresh folder, timed
from the sweep's own "N run ... s (R runs/s)" line (what a user sees). Printed per round and
as medians, with each engine's ratio to the local engine's. The joined cluster is started
(`ray start --head --block`) before that invocation and stopped after it, outside the timed
window, so its idle daemons do not share the cores with the other variants.

    python tools/bench_sweep.py [--rounds 3] [--jobs 2] [--spec SPEC.yaml]
    RTCTL_INTERPRETED=1 python tools/bench_sweep.py   # with a compiled build: the sources
"""

from __future__ import annotations

import argparse
import contextlib
import os
import re
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

SPEC = """
set: {duration_s: 10.0, log.can_frames: false}
grid:
  controller.kp: [2.0, 3.0, 4.0, 5.0, 6.0, 8.0, 10.0, 12.0]
seeds: 8
"""

RATE = re.compile(r"^(\d+) run, .* \(([\d.]+) runs/s\)$", re.MULTILINE)


@contextlib.contextmanager
def running_cluster(jobs: int, folder: Path) -> Iterator[str]:
    """A head node of `jobs` CPUs for the duration, as `ray start` leaves one for a user; its
    GCS address (`--block` keeps it a child of ours, so stopping it stops only this one)."""
    ray_cli = Path(sys.executable).with_name("ray")
    folder.mkdir(parents=True, exist_ok=True)
    log = (folder / "ray-start.log").open("w")
    start = ["start", "--head", "--block", "--port", "0", "--num-cpus", str(jobs)]
    quiet = ["--include-dashboard", "false", "--temp-dir", str(folder / "ray")]
    head = subprocess.Popen(
        [str(ray_cli), *start, *quiet],
        stdout=log,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        address = _wait_for_address(folder / "ray-start.log", head)
        yield address
    finally:
        head.send_signal(signal.SIGTERM)
        head.wait(timeout=120)
        log.close()


def _wait_for_address(log: Path, head: subprocess.Popen[str]) -> str:
    found = re.compile(r"--address='([^']+)'")
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        match = found.search(log.read_text())
        if match:
            return match.group(1)
        if head.poll() is not None:
            sys.exit(f"ray start failed:\n{log.read_text()[-2000:]}")
        time.sleep(0.2)
    sys.exit("ray start: no address within 120 s")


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
    parser.add_argument("--json", metavar="FILE", help="write the figure for the docs")
    args = parser.parse_args()
    variants = {
        "local --jobs 1": ["--jobs", "1"],
        f"local --jobs {args.jobs}": ["--jobs", str(args.jobs)],
        f"ray --jobs {args.jobs}": ["--engine", "ray", "--jobs", str(args.jobs)],
        "ray --address": ["--engine", "ray", "--address"],
    }
    from rtctl import native

    print(native.describe())  # RTCTL_INTERPRETED=1 passes to the sweeps, and so to their workers
    rates: dict[str, list[float]] = {name: [] for name in variants}
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        spec = args.spec or folder / "spec.yaml"
        if args.spec is None:
            spec.write_text(SPEC)
        spec_text = spec.read_text()  # the temporary folder goes at the end of this block
        for i in range(args.rounds):
            for k, (name, extra) in enumerate(variants.items()):
                out = folder / f"{i}-{k}"
                if name == "ray --address":
                    with running_cluster(args.jobs, folder / f"cluster-{i}") as address:
                        rate = invoke(spec, out, [*extra, address])
                else:
                    rate = invoke(spec, out, extra)
                rates[name].append(rate)
                print(f"round {i + 1}: {name:<16} {rate:.2f} runs/s", flush=True)
    data = {"rounds": args.rounds, "jobs": args.jobs, "spec": spec_text, "rates": rates}
    data["build"] = native.describe()
    print()
    print(render(data))
    if args.json:
        from rtctl.app.provenance import write_figure

        print(f"wrote {write_figure(args.json, 'tools/bench_sweep.py', data)}")


def render(data: dict[str, Any]) -> str:
    """The throughput as the docs show it (tools/render_docs.py)."""
    rates = data["rates"]
    medians = {name: statistics.median(values) for name, values in rates.items()}
    one, many, ray, joined = medians.values()
    lines = [
        f"{data['build']}; the spec below, {data['rounds']} rounds, each variant a fresh "
        "`rtctl sweep` into a fresh folder, one after the other each round; runs/s:",
        "",
        "| variant | median runs/s | each round |",
        "|---|---|---|",
    ]
    for name, values in rates.items():
        each = ", ".join(f"{v:.2f}" for v in values)
        lines.append(f"| `{name}` | {medians[name]:.2f} | {each} |")
    lines += [
        "",
        f"Local, {data['jobs']} jobs against one: {many / one:.2f}×; Ray with its own cluster "
        f"against local: {ray / many:.2f}×; Ray joining a running cluster against local: "
        f"{joined / many:.2f}×.",
        "",
        "```yaml",
        data["spec"].strip(),
        "```",
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    main()
