"""`rtctl bench`: figures a user can trust, each measured side by side with its reference.

1. Wake latency of the rtctl loop (simulated rig, 1 kHz, logging on) against `cyclictest`
   (Debian's rt-tests) at the same priority and CPU, back to back: plain, with SCHED_FIFO and
   a spin window, and both again with `stress-ng` loading the other core.
2. Cycle budget: p99 of compute and of SYNC-to-feedback as a share of the period.
3. Lockstep speed: simulated seconds per wall second with logging on and off, and the floor:
   the same loop against the plant with no bus in between.
4. Logger headroom: records per second the recorder process sustains, as a multiple of what
   1 kHz needs.
5. CAN bus load of the protocol at each loop rate, at the configured bitrate.

It prints a table and writes the figures as JSON. It is a benchmark, not a test: the machine
it runs on is part of what it measures.
"""

from __future__ import annotations

import os
import platform
import shutil
import statistics
import subprocess
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from rtctl import native
from rtctl.app.provenance import write_figure
from rtctl.app.run import RunResult, execute
from rtctl.config import RunConfig, load_config
from rtctl.config.rerun_mode import Off, Save
from rtctl.core.timing import LatencyHistogram
from rtctl.protocol.busload import bus_load
from rtctl.telemetry import topics
from rtctl.telemetry.recorder import Recorder

SPIN_S = 0.0003
PERIOD_US = 1000  # the benchmark runs at 1 kHz


def _percentiles(hist: LatencyHistogram) -> dict[str, float]:
    return {
        "p50": hist.percentile(50),
        "p99": hist.percentile(99),
        "p99.9": hist.percentile(99.9),
        "max": hist.max,
        "samples": hist.n,
        # Wakes a whole period late or worse: at 1 kHz each one is a missed deadline for any
        # loop, the OS's own count of overruns it would force.
        "late_by_a_period": hist.at_least(PERIOD_US),
    }


def cyclictest(seconds: float, priority: int, cpu: int | None) -> dict[str, float] | None:
    """cyclictest at 1 kHz (clock_nanosleep, absolute deadlines), or None if not installed."""
    if shutil.which("cyclictest") is None:
        return None
    with tempfile.TemporaryDirectory() as tmp:
        hist_path = Path(tmp) / "hist.txt"
        cmd = [
            "cyclictest",
            "-m",
            "-i",
            "1000",
            "-l",
            str(round(seconds * 1000)),
            "-q",
            "-h",
            "20000",
            f"--histfile={hist_path}",
        ]
        if priority:
            cmd += ["-p", str(priority)]
        if cpu is not None:
            cmd += ["-a", str(cpu)]
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        return _percentiles(parse_cyclictest_histogram(hist_path.read_text()))


def parse_cyclictest_histogram(text: str) -> LatencyHistogram:
    """cyclictest's `--histfile` output (one thread) as our histogram: bucket b holds
    latencies in [b, b+1) µs, as ours does; overflows go to the last bin, the max is kept."""
    hist = LatencyHistogram()
    for line in text.splitlines():
        if line.startswith("# Max Latencies:"):
            hist.max = max(hist.max, float(line.split(":")[1]))
        elif line.startswith("# Histogram Overflows:"):
            overflows = int(line.split(":")[1])
            hist.counts[-1] += overflows
            hist.n += overflows
        elif line and not line.startswith("#"):
            bucket, count = line.split()[:2]
            hist.counts[min(int(bucket), len(hist.counts) - 1)] += int(count)
            hist.n += int(count)
    return hist


def rtctl_realtime(
    seconds: float, priority: int, cpu: int | None, spin_s: float, out: Path
) -> RunResult:
    sets = [
        "clock=realtime",
        f"duration_s={seconds}",
        "safety.max_lost_feedback=100000",
        "safety.heartbeat_timeout_s=1000",
        "sim.amplifier.command_timeout_s=10",
    ]
    if priority:
        sets += [
            f"realtime.sched_fifo_priority={priority}",
            "realtime.mlockall=true",
            "realtime.gc=freeze",
            "realtime.switch_interval_s=0.0002",
        ]
    if cpu is not None:
        sets.append(f"realtime.cpus=[{cpu}]")
    if spin_s:
        sets.append(f"realtime.spin_s={spin_s}")
    return execute(load_config(None, sets), out)


@contextmanager
def stress(cpu: int | None, enabled: bool) -> Iterator[None]:
    if not enabled or shutil.which("stress-ng") is None:
        yield
        return
    cmd = ["stress-ng", "--cpu", "1", "--quiet", "--timeout", "3600s"]
    if cpu is not None:
        cmd = ["taskset", "-c", str(cpu), *cmd]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        time.sleep(0.5)
        yield
    finally:
        proc.terminate()
        proc.wait()


def lockstep_speed(seconds: float, repeats: int) -> dict[str, float]:
    """Medians over `repeats`, the three variants interleaved so they share the machine."""
    on: list[float] = []
    off: list[float] = []
    floor: list[float] = []
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(repeats):
            for sets, bucket, record in (
                ([], on, True),
                ([], off, False),
                (["backend=direct"], floor, False),
            ):
                cfg = load_config(None, [f"duration_s={seconds}", *sets])
                result = execute(cfg, Path(tmp) / "speed.mcap" if record else None, record=record)
                bucket.append(result.simulated_s / (result.wall_s + result.drain_s))
    med = statistics.median
    return {
        "logging_on": med(on),
        "logging_off": med(off),
        "floor_no_can": med(floor),
        "can_path_vs_floor": med(floor) / med(off),
    }


def logger_headroom(cycles: int = 100_000, rerun: bool = False) -> dict[str, float]:
    """Push a run's worth of records (a cycle row, a plant row and four frames per cycle) as
    fast as the producer can into a live recorder, and time until all is on disk; with
    `rerun`, the recorder also streams to a Rerun recording file."""
    with tempfile.TemporaryDirectory() as tmp:
        rec = Recorder(
            Path(tmp) / "headroom.mcap",
            {"config": "", "version": ""},
            cycle_capacity=cycles,
            can_capacity=4 * cycles,
            with_plant=True,
            with_can=True,
            time_base_ns=0,
            rerun=Save(str(Path(tmp) / "headroom.rrd")) if rerun else Off(),
        )
        rec.start()
        cycle_row = (0.0,) * len(topics.CYCLE_FIELDS)
        plant_row = (0.0,) * len(topics.PLANT_FIELDS)
        assert rec.plant is not None and rec.can is not None
        t0 = time.perf_counter()
        for k in range(cycles):
            t = k * 1e-3
            rec.cycle.push(t, k, *cycle_row[2:])
            rec.plant.push(t, *plant_row[1:])
            for fid in (0x080, 0x181, 0x182, 0x201):
                rec.can.push(t, fid, 8, 1, b"\x01\x02\x03\x04\x05\x06\x07\x08")
        stats = rec.close()
        elapsed = time.perf_counter() - t0
    messages = sum(stats.messages.values())
    per_cycle = messages / cycles
    return {
        "messages_per_s": messages / elapsed,
        "rerun_dropped_rows": float(stats.rerun_dropped),
        "cycles_per_s": cycles / elapsed,
        "multiple_of_1khz": cycles / elapsed / 1000.0,
        "messages_per_cycle": per_cycle,
        "dropped": float(sum(stats.dropped.values())),
    }


def _row(name: str, f: dict[str, float] | None) -> str:
    if f is None:
        return f"  {name:<44} (cyclictest not installed: apt-get install rt-tests)"
    return f"  {name:<44} {f['p50']:>7.0f} {f['p99']:>8.0f} {f['p99.9']:>8.0f} {f['max']:>9.0f}"


def run_bench(seconds: float, repeats: int, out: Path, with_stress: bool) -> dict[str, Any]:
    cpus = os.cpu_count() or 1
    loop_cpu = cpus - 1 if cpus > 1 else None
    other_cpu = 0 if cpus > 1 else None
    results: dict[str, Any] = {
        "machine": {
            "cpus": cpus,
            "python": platform.python_version(),
            "kernel": platform.release(),
            "processor": platform.processor(),
            "hot_path": native.describe(),  # compiled (tools/build_native.py) or not
        },
        "seconds": seconds,
    }
    wake: dict[str, Any] = {}
    budget: dict[str, Any] = {}
    print(f"rtctl bench: {seconds:g} s per latency run; this takes a few minutes", flush=True)
    scenarios = [("plain", 0, None, 0.0, False), ("fifo+spin", 80, loop_cpu, SPIN_S, False)]
    if with_stress:
        scenarios += [
            ("plain, loaded", 0, None, 0.0, True),
            ("fifo+spin, loaded", 80, loop_cpu, SPIN_S, True),
        ]
    with tempfile.TemporaryDirectory() as tmp:
        for name, prio, cpu, spin, loaded in scenarios:
            with stress(other_cpu, loaded):
                ref = cyclictest(seconds, prio, cpu)
                result = rtctl_realtime(seconds, prio, cpu, spin, Path(tmp) / f"{name}.mcap")
            s = result.stats
            mine = _percentiles(s.wake_latency)
            wake[name] = {
                "cyclictest": ref,
                "rtctl": mine,
                "overruns": s.overruns,
                "cycles": s.cycles,
                "log_drops": sum(result.recorder.dropped.values()) if result.recorder else 0,
                "p99_ratio": mine["p99"] / ref["p99"] if ref and ref["p99"] else None,
            }
            period_us = 1e6 / result.config.rate_hz
            budget[name] = {
                "compute_p99_share": s.compute.percentile(99) / period_us,
                "sync_to_feedback_p99_share": s.sync_to_feedback.percentile(99) / period_us,
            }
            print(f"  done: {name}", flush=True)
    results["wake_latency_us"] = wake
    results["cycle_budget"] = budget
    results["lockstep"] = lockstep_speed(min(seconds, 20.0), repeats)
    results["logger"] = logger_headroom()
    results["logger_with_rerun"] = logger_headroom(rerun=True)
    config = RunConfig()
    results["bus_load"] = {
        f"{rate:g} Hz": {
            "nominal": bus_load(rate, config.can.bitrate).nominal,
            "worst_case": bus_load(rate, config.can.bitrate).worst_case,
        }
        for rate in (250.0, 500.0, 1000.0, 2000.0)
    }
    results["bus_load"]["max_rate_hz"] = bus_load(1000.0, config.can.bitrate).max_rate_hz
    print("\n" + render(results).strip("`\n"))
    write_figure(out, "rtctl.app.bench", results)
    print(f"\nwrote {out}")
    return results


QUIET_P99_US = 200.0  # cyclictest's own p99, unprivileged, on a quiet 2-core host: 89-109


def host_kind(wake: dict[str, Any]) -> str:
    """What kind of host the ratios were taken on, judged by cyclictest itself: the same
    ratio means little on a host whose reference is as noisy as the figure under test."""
    plain = wake.get("plain", {}).get("cyclictest")
    if not plain:
        return "unknown (cyclictest not installed)"
    late = sum(
        (w["cyclictest"] or {}).get("late_by_a_period", 0) for w in wake.values() if w["cyclictest"]
    )
    if plain["p99"] <= QUIET_P99_US and not late:
        kind = "quiet"
    else:
        kind = "noisy (ratios hold like against like; absolute figures are the host's)"
    return (
        f"{kind}: cyclictest unprivileged p50 {plain['p50']:.0f} / p99 {plain['p99']:.0f} µs, "
        f"{late:.0f} wakes a period late or worse across its runs"
    )


def render(r: dict[str, Any]) -> str:
    """The bench's figures as text (printed, and in the docs through tools/render_docs.py)."""
    lines: list[str] = []
    print = lines.append
    m = r["machine"]
    print(f"machine: {m['cpus']} CPUs, Linux {m['kernel']}, Python {m['python']}")
    print(f"build: {m.get('hot_path', 'hot path interpreted')}")
    print("\n1. wake latency at 1 kHz, µs (rtctl: simulated rig over CAN, logging on)")
    print(f"  {'':<44} {'p50':>7} {'p99':>8} {'p99.9':>8} {'max':>9}")
    for name, w in r["wake_latency_us"].items():
        print(_row(f"cyclictest, {name}", w["cyclictest"]))
        print(_row(f"rtctl,      {name}", w["rtctl"]))
        ratio = w["p99_ratio"]
        ratio_text = f"{ratio:.2f}" if ratio is not None else "n/a"
        ref = w["cyclictest"]
        forced = f"{ref['late_by_a_period']:.0f}" if ref else "n/a"
        print(
            f"  {'':<44} rtctl p99 / cyclictest p99 = {ratio_text}; "
            f"overruns {w['overruns']} in {w['cycles']} cycles; log drops {w['log_drops']}\n"
            f"  {'':<44} cyclictest woke a period (1 ms) late or worse {forced} times"
        )
    print(f"  host: {host_kind(r['wake_latency_us'])}")
    print("\n2. cycle budget (p99 as a share of the 1 ms period)")
    for name, b in r["cycle_budget"].items():
        print(
            f"  {name:<20} compute {100 * b['compute_p99_share']:5.1f} %   "
            f"SYNC to feedback {100 * b['sync_to_feedback_p99_share']:5.1f} %"
        )
    ls = r["lockstep"]
    print("\n3. lockstep speed (simulated s per wall s, end to end, medians)")
    print(
        f"  logging on {ls['logging_on']:.1f}x, logging off {ls['logging_off']:.1f}x, "
        f"no CAN (floor) {ls['floor_no_can']:.1f}x: the CAN path is "
        f"{ls['can_path_vs_floor']:.2f}x slower than the floor"
    )
    print("\n4. logger headroom")
    for name, key in (("MCAP", "logger"), ("MCAP + Rerun", "logger_with_rerun")):
        lg = r[key]
        print(
            f"  {name:<13} {lg['messages_per_s']:.0f} messages/s = {lg['cycles_per_s']:.0f} "
            f"cycles/s = {lg['multiple_of_1khz']:.1f}x what 1 kHz needs; dropped "
            f"{lg['dropped']:.0f}, rows not streamed to Rerun {lg['rerun_dropped_rows']:.0f}"
        )
    print("\n5. CAN bus load at 1 Mbit/s (nominal / worst-case bit stuffing)")
    for rate, load in r["bus_load"].items():
        if isinstance(load, dict):
            print(
                f"  {rate:>8}: {100 * load['nominal']:5.1f} % / {100 * load['worst_case']:5.1f} %"
            )
    print(f"  highest rate the bus carries: {r['bus_load']['max_rate_hz']:.0f} Hz")
    return (
        "```\n" + "\n".join(line.rstrip() for text in lines for line in text.split("\n")) + "\n```"
    )
