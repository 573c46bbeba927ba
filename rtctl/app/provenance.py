"""Where a figure comes from: when, at which commit, from which build, on what kind of host,
by which command. Every tool that measures writes this beside its figures, and the docs print
it under each one (tools/render_docs.py), so no figure is read without its circumstances.

The host's kind is what can be read cheaply and honestly: CPUs and their model, the
virtualisation, the kernel, Python, and how much CPU time the hypervisor stole from this
guest over one second (on a shared host the number that says most about its noise).
"""

from __future__ import annotations

import datetime
import os
import platform
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from rtctl import __version__, native

ROOT = Path(__file__).resolve().parents[2]


def commit() -> str:
    """The checkout's commit (with '-dirty' for uncommitted changes), or the version of an
    installed build outside a checkout."""
    try:
        done = subprocess.run(
            ["git", "-C", str(ROOT), "describe", "--always", "--dirty", "--abbrev=10"],
            capture_output=True,
            text=True,
            timeout=10,
        )
    except (OSError, subprocess.TimeoutExpired):
        return __version__
    return done.stdout.strip() if done.returncode == 0 and done.stdout.strip() else __version__


def build() -> str:
    """compiled (the hot path's mypyc extensions in place) or interpreted."""
    compiled = native.compiled_modules()
    if not compiled:
        return "interpreted"
    return f"compiled ({len(compiled)} of {len(native.HOT_PATH)} hot-path modules)"


def _cpu_times() -> list[int] | None:
    try:
        fields = Path("/proc/stat").read_text().splitlines()[0].split()[1:]
    except (OSError, IndexError):
        return None
    return [int(f) for f in fields]


def steal_share(seconds: float = 1.0) -> float | None:
    """The share of CPU time the hypervisor took from this guest over `seconds` (Linux)."""
    before = _cpu_times()
    time.sleep(seconds)
    after = _cpu_times()
    if before is None or after is None or len(before) < 8:
        return None
    delta = [b - a for a, b in zip(before, after, strict=False)]
    total = sum(delta[:8])
    return delta[7] / total if total > 0 else None


def _virtualisation() -> str:
    """A virtual machine (the CPU says so), in a container (systemd-detect-virt), or not."""
    try:
        vm = "hypervisor" in Path("/proc/cpuinfo").read_text().split()
    except OSError:
        vm = False
    try:
        done = subprocess.run(["systemd-detect-virt"], capture_output=True, text=True, timeout=5)
        detected = done.stdout.strip()
    except (OSError, subprocess.TimeoutExpired):
        detected = ""
    container = detected in ("docker", "podman", "lxc", "lxc-libvirt", "systemd-nspawn")
    kind = "a virtual machine" if vm else "bare metal" if detected == "none" else "unknown"
    return f"{kind}, in a {detected} container" if container else kind


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def host() -> dict[str, Any]:
    steal = steal_share()
    return {
        "cpus": os.cpu_count(),
        "cpu": _cpu_model(),
        "virtualisation": _virtualisation(),
        "kernel": platform.release(),
        "python": platform.python_version(),
        "steal_share": steal,
    }


def _program(script: Path) -> list[str]:
    """The program as a user types it: `rtctl` (run as such or as `python -m rtctl`), or
    `python tools/NAME.py`."""
    if script.name in ("rtctl", "__main__.py"):
        return ["rtctl"]
    if script.parent.name == "tools":
        return ["python", f"tools/{script.name}"]
    return [script.name]


def stamp(argv: list[str] | None = None) -> dict[str, Any]:
    """The provenance of figures measured now, by the command `argv` (default: this one)."""
    now = datetime.datetime.now(datetime.UTC)
    command = argv if argv is not None else [*_program(Path(sys.argv[0])), *sys.argv[1:]]
    return {
        "date": now.strftime("%Y-%m-%d %H:%M UTC"),
        "commit": commit(),
        "build": build(),
        "host": host(),
        "command": command,
    }


def describe(provenance: dict[str, Any]) -> str:
    """One line for under a figure."""
    h = provenance["host"]
    steal = h.get("steal_share")
    noise = f"; CPU steal {100 * steal:.0f} % at the start" if steal is not None else ""
    return (
        f"Measured {provenance['date']} at commit {provenance['commit']}, "
        f"{provenance['build']} build, on {h['cpus']} × {h['cpu']} ({h['virtualisation']}, "
        f"Linux {h['kernel']}, Python {h['python']}{noise}) by "
        f"`{' '.join(provenance['command'])}`."
    )


def write_figure(
    path: str | Path,
    renderer: str,
    data: dict[str, Any],
    argv: list[str] | None = None,
    started: dict[str, Any] | None = None,
) -> Path:
    """`data` with its provenance, for tools/render_docs.py: `renderer` names the module whose
    `render(data)` writes it as markdown (a tool as tools/NAME.py, or a module of rtctl).
    `started`: the stamp taken when the measurement began (a run of many minutes): a commit
    made or a file edited while it ran is not what it measured, and a stamp taken as the
    figure is written would name it (a 24-minute validation was stamped with a docs commit
    made under it, and "-dirty" for an edit it never ran)."""
    import json

    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    provenance = started if started is not None else stamp(argv)
    figure = {"renderer": renderer, "provenance": provenance, "data": data}
    target.write_text(json.dumps(figure, indent=1, default=float) + "\n")
    return target
