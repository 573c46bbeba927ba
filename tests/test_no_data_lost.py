"""Stops from outside: signals stop like a completed run, a killed run leaves a readable file,
a full disk ends in a safe stop. These run `rtctl` as a user would, in its own process."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from rtctl.protocol.codec import load_protocol
from rtctl.telemetry import topics
from rtctl.telemetry.mcap_format import read_topic

MAGIC = b"\x89MCAP0\r\n"


def start(out: Path, *args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "rtctl", "run", "--duration", "600", "--out", str(out), *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )


def wait_for_data(out: Path, proc: subprocess.Popen[str], size: int = 1_000_000) -> None:
    """Until the file holds several chunks (a chunk is ~1 MB before compression)."""
    deadline = time.monotonic() + 60
    while not (out.exists() and out.stat().st_size > size):
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "the run wrote nothing"
        time.sleep(0.1)


def contiguous_cycles(path: Path) -> int:
    cycles = [c["cycle"] for c in read_topic(path, topics.CONTROL)]
    assert cycles == list(range(len(cycles)))
    return len(cycles)


def last_command(path: Path) -> tuple[int, float]:
    frames = [f for f in read_topic(path, topics.CAN) if f["id"] == 0x201]
    values = load_protocol().command.unpack(bytes.fromhex(frames[-1]["data"]))
    assert values is not None
    return values[1], values[3]


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_stops_the_run_like_a_completed_one(tmp_path: Path, sig: int) -> None:
    out = tmp_path / "run.mcap"
    proc = start(out)
    wait_for_data(out, proc)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    name = signal.Signals(sig).name
    assert proc.returncode == 0, err
    assert f"stopped by {name}" in err and "Traceback" not in err, err
    assert out.read_bytes().endswith(MAGIC), err  # finalised
    assert contiguous_cycles(out) > 1000
    events = read_topic(out, topics.EVENTS)
    assert events[-1]["kind"] == "stop", events[-3:]
    assert events[-1]["message"] == f"stopped by {name}", events[-3:]
    assert last_command(out) == (0, 0.0)  # the amplifier was disabled


def test_killed_controller_leaves_a_finished_file(tmp_path: Path) -> None:
    """SIGKILL of the controller alone: the recorder sees its parent go, drains, finishes."""
    out = tmp_path / "run.mcap"
    proc = start(out)
    wait_for_data(out, proc)
    proc.kill()
    proc.wait(timeout=30)
    deadline = time.monotonic() + 60
    while not out.read_bytes().endswith(MAGIC):
        assert time.monotonic() < deadline, "the recorder did not finish the file"
        time.sleep(0.2)
    assert contiguous_cycles(out) > 1000


def test_killed_process_group_leaves_everything_up_to_the_last_flush(tmp_path: Path) -> None:
    out = tmp_path / "run.mcap"
    proc = start(out)
    wait_for_data(out, proc, size=3_000_000)  # several chunks, each closed by a flush
    os.killpg(proc.pid, signal.SIGKILL)  # controller and recorder at once
    proc.wait(timeout=30)
    time.sleep(0.5)
    data = out.read_bytes()
    assert not data.endswith(MAGIC)  # never finalised...
    recovered = contiguous_cycles(out)
    assert recovered > 1000  # ...yet every flushed chunk reads back, in order


def test_an_unwritable_file_is_refused_before_anything_moves() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "rtctl", "run", "--duration", "30", "--out", "/dev/full"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 1
    assert proc.stderr.strip() == "rtctl: recorder: cannot write /dev/full: No space left on device"
    assert proc.stdout == ""


def _file_size_limit(limit: int) -> None:
    # Writes past the limit then fail with EFBIG (Python ignores SIGXFSZ, and so does the
    # recorder it spawns, which inherits the limit): a disk that fills mid-run.
    import resource

    resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))


def test_a_disk_that_fills_during_the_run_is_a_safe_stop(tmp_path: Path) -> None:
    out = tmp_path / "run.mcap"
    proc = subprocess.run(
        [sys.executable, "-m", "rtctl", "run", "--duration", "600", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=300,
        preexec_fn=lambda: _file_size_limit(3_000_000),
    )
    assert proc.returncode == 1, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert lines[0] == (
        f"rtctl: recorder: cannot write {out}: File too large; "
        "the file keeps what was written before"
    )
    assert lines[1].startswith(f"rtctl: safe stop: recorder: cannot write {out}")
    assert "Traceback" not in proc.stderr
    assert 0 < out.stat().st_size <= 3_000_000
    assert contiguous_cycles(out) > 1000  # what was written before the disk filled reads back


def test_a_second_signal_stops_at_once_and_keeps_what_was_flushed(tmp_path: Path) -> None:
    out = tmp_path / "run.mcap"
    proc = start(out)
    wait_for_data(out, proc)
    proc.send_signal(signal.SIGINT)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    assert "stopped by SIGINT" in err and "Traceback" not in err, err
    assert contiguous_cycles(out) > 1000  # every flushed chunk still reads back
