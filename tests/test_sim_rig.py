"""`rtctl sim-rig`: the simulated rig in a process of its own, the controller in another, on a
bus both join. Between processes of one host python-can's `udp_multicast` carries the frames
(no SocketCAN needed); RTCTL_TEST_CAN_CHANNEL (vcan0, or a real bus with nothing else on it)
adds the same over SocketCAN at the rig's own rate."""

from __future__ import annotations

import os
import random
import subprocess
import sys
from pathlib import Path

import pytest

from rtctl.app.sim_rig import serve
from rtctl.config import load_config
from rtctl.errors import ConfigError
from rtctl.telemetry import topics
from rtctl.telemetry.mcap_format import read_topic

REAL_BUS = os.environ.get("RTCTL_TEST_CAN_CHANNEL")
RTCTL = (sys.executable, "-m", "rtctl")


def _group() -> str:
    """A multicast group of this test's own: concurrent runs do not hear each other."""
    return f"239.{random.randint(64, 250)}.{random.randint(0, 255)}.{random.randint(1, 254)}"


def _hardware_in_the_loop(
    tmp_path: Path, protocol: str, bus: list[str], rate: float, timeout_s: float
) -> tuple[subprocess.CompletedProcess[str], str]:
    rig = subprocess.Popen(
        [*RTCTL, "sim-rig", "--set", f"protocol={protocol}", *bus, "--duration", "30"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert rig.stdout is not None
        banner = rig.stdout.readline()
        assert banner.startswith(f"rtctl sim-rig: the simulated {protocol} rig on"), banner
        run = subprocess.run(
            [
                *RTCTL,
                "run",
                *("--set", f"protocol={protocol}", "--set", "backend=can"),
                *("--set", "clock=realtime", "--set", f"rate_hz={rate}"),
                *("--set", f"can.feedback_timeout_s={timeout_s}"),
                # a shared host's scheduler, not the rig, is what loses the odd answer here
                *("--set", "safety.max_lost_feedback=100"),
                *bus,
                *("--duration", "2", "--control", "off", "--out", str(tmp_path / "hil.mcap")),
            ],
            capture_output=True,
            text=True,
            timeout=120,
        )
    finally:
        rig.terminate()
        out, err = rig.communicate(timeout=30)
    assert rig.returncode == 0, err
    return run, out


@pytest.mark.parametrize("protocol", ["testbed", "cia402"])
def test_the_rig_and_the_controller_in_two_processes(tmp_path: Path, protocol: str) -> None:
    bus = ["--set", "can.interface=udp_multicast", "--set", f"can.channel={_group()}"]
    run, rig_said = _hardware_in_the_loop(tmp_path, protocol, bus, rate=200.0, timeout_s=0.004)
    assert run.returncode == 0, run.stderr
    assert "stop: completed" in run.stdout
    # the rig saw the controller's cycles and no command it should not have acted on
    assert "syncs " in rig_said and "unsafe_commands" not in rig_said
    control = read_topic(tmp_path / "hil.mcap", topics.CONTROL)
    assert 0.9 * 400 <= len(control) <= 400  # 2 s at 200 Hz, less any cycle overrun skipped
    # the controller tracked the rig in the other process: it moved, and followed
    assert max(abs(r["velocity"]) for r in control) > 0.01
    error = sum(r["error"] ** 2 for r in control)
    assert error < 0.1 * sum(r["reference"] ** 2 for r in control)


def test_a_bus_no_other_process_can_join_is_refused_in_one_line() -> None:
    with pytest.raises(ConfigError, match=r"can\.interface: expected a bus another process"):
        serve(load_config(None, []), 0.1)
    done = subprocess.run([*RTCTL, "sim-rig", "--duration", "0.1"], capture_output=True, text=True)
    assert done.returncode == 2 and done.stderr.count("\n") == 1
    assert "python-can's virtual bus lives inside one process" in done.stderr


@pytest.mark.realbus
@pytest.mark.skipif(not REAL_BUS, reason="set RTCTL_TEST_CAN_CHANNEL (e.g. vcan0) to run")
@pytest.mark.parametrize("protocol", ["testbed", "cia402"])
def test_the_rig_and_the_controller_apart_over_socketcan(tmp_path: Path, protocol: str) -> None:
    bus = ["--set", "can.interface=socketcan", "--set", f"can.channel={REAL_BUS}"]
    run, _ = _hardware_in_the_loop(tmp_path, protocol, bus, rate=1000.0, timeout_s=0.0005)
    assert run.returncode == 0, run.stderr
    assert "stop: completed" in run.stdout
