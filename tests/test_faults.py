"""Each injected fault and what the controller does: ridden through and counted when within
tolerance, a safe stop within the configured cycles when beyond it. The whole stack runs in
lockstep over the simulated bus, so every outcome is exact and reproducible."""

from __future__ import annotations

import itertools
import uuid
from pathlib import Path

import pytest

from rtctl.app.run import RunResult, execute
from rtctl.config import load_config
from rtctl.config.shipped import config_dir
from rtctl.protocol.codec import load_protocol
from rtctl.telemetry import topics
from rtctl.telemetry.mcap_format import read_topic
from sim.rig_device import SimRigDevice
from tests.conftest import run

MOVING = ("reference.kind=constant", "reference.value=0.2")


def device(result: RunResult) -> SimRigDevice:
    dev = result.extras["device"]
    assert isinstance(dev, SimRigDevice)
    return dev


def assert_safe(result: RunResult) -> None:
    """No non-zero command ever reached an amplifier that was not enabled."""
    assert device(result).counters.unsafe_commands == 0


def test_dropped_feedback_within_tolerance_is_ridden_through() -> None:
    result = run(None, "duration_s=5", "sim.faults.drop_feedback=0.02")
    dropped = device(result).faults.counts.dropped
    assert result.stats.stop_reason == "completed"
    assert 50 < dropped < 150
    assert result.stats.lost_feedback == dropped
    assert result.link.syncs - result.link.feedback == dropped  # each drop a SYNC unanswered
    assert_safe(result)


def test_delayed_feedback_arrives_stale_and_is_rejected() -> None:
    result = run(None, "duration_s=5", "sim.faults.delay_feedback=0.05")
    delayed = device(result).faults.counts.delayed
    assert result.stats.stop_reason == "completed" and delayed > 100
    assert result.link.stale_frames == delayed
    assert result.stats.lost_feedback == delayed
    assert_safe(result)


def test_duplicated_feedback_is_rejected_and_counted() -> None:
    result = run(None, "duration_s=3", "sim.faults.duplicate_feedback=0.1")
    duplicated = device(result).faults.counts.duplicated
    assert result.stats.stop_reason == "completed" and duplicated > 100
    assert result.link.duplicate_frames == duplicated
    assert result.stats.lost_feedback == 0


def test_corrupted_feedback_fails_its_checksum() -> None:
    result = run(None, "duration_s=5", "sim.faults.corrupt_feedback=0.03")
    corrupted = device(result).faults.counts.corrupted
    assert result.stats.stop_reason == "completed" and corrupted > 50
    assert result.link.malformed_frames == corrupted
    assert result.stats.lost_feedback == corrupted


def test_error_frames_are_counted_and_ignored() -> None:
    result = run(None, "duration_s=2", "sim.faults.error_frames=0.1")
    assert result.stats.stop_reason == "completed"
    assert result.link.error_frames == device(result).faults.counts.error_frames > 100
    assert result.stats.lost_feedback == 0


def test_too_many_lost_frames_in_a_row_stop_safely() -> None:
    result = run(None, "duration_s=5", "sim.faults.drop_feedback=0.9", "safety.max_lost_feedback=5")
    assert result.stats.safe_stop
    assert result.stats.stop_reason == "no valid feedback for 6 cycles (limit 5)"
    assert result.stats.cycles < 200


def test_silent_device_stops_within_the_feedback_limit() -> None:
    result = run(None, "duration_s=5", "sim.faults.silent_at_s=1.0")
    assert result.stats.safe_stop
    assert result.stats.stop_reason == "no valid feedback for 11 cycles (limit 10)"
    assert result.stats.cycles == 1000 + 10  # cycles 1000..1009 lost, the 11th stops it


def test_lost_heartbeat_stops_when_the_feedback_watchdog_is_relaxed() -> None:
    result = run(
        None,
        "duration_s=5",
        "sim.faults.silent_at_s=1.0",
        "safety.max_lost_feedback=100000",
        "safety.heartbeat_timeout_s=0.3",
    )
    assert result.stats.safe_stop
    assert result.stats.stop_reason.startswith("servo heartbeat lost")
    # the last heartbeat came at t = 0.9 s; the stop comes 0.3 s later, to the cycle
    assert result.stats.cycles == pytest.approx(1200, abs=2)


def test_frozen_encoder_is_caught() -> None:
    result = run(None, "duration_s=5", *MOVING, "sim.faults.freeze_encoder_at_s=1.0")
    assert result.stats.safe_stop and result.stats.stop_reason.startswith("encoder frozen")
    assert 1000 + 100 <= result.stats.cycles <= 1000 + 101


def test_encoder_jump_is_caught_at_once() -> None:
    result = run(None, "duration_s=5", *MOVING, "sim.faults.encoder_jump_at_s=1.0")
    assert result.stats.safe_stop and result.stats.stop_reason.startswith("encoder jump")
    assert result.stats.cycles == 1000


def test_amplifier_fault_stops_at_once(tmp_path: Path) -> None:
    result = run(tmp_path, "duration_s=5", "sim.faults.amplifier_fault_at_s=1.0")
    assert result.stats.safe_stop
    assert result.stats.stop_reason == "amplifier fault: overcurrent"
    assert result.stats.cycles == 1000
    events = read_topic(tmp_path / "run.mcap", topics.EVENTS)
    assert [e["kind"] for e in events] == ["start", "enabled", "safe_stop", "link", "stop"]
    assert events[2]["message"] == "amplifier fault: overcurrent"
    assert_safe(result)


def test_fault_at_start_stops_unless_reset_is_asked() -> None:
    stuck = run(None, "duration_s=1", "sim.faults.amplifier_fault_at_s=0")
    assert stuck.stats.safe_stop
    assert stuck.stats.stop_reason.startswith("amplifier in fault at start")
    cleared = run(
        None,
        "duration_s=1",
        "sim.faults.amplifier_fault_at_s=0",
        "safety.reset_fault_at_start=true",
    )
    assert cleared.stats.stop_reason == "completed"
    assert device(cleared).counters.fault_resets == 1
    assert_safe(cleared)


def test_velocity_limit_is_a_fault_stop() -> None:
    result = run(
        None,
        "duration_s=2",
        "reference.kind=constant",
        "reference.value=0.6",
        "safety.max_velocity=0.5",
    )
    assert result.stats.safe_stop
    assert result.stats.stop_reason.startswith("velocity 0.6 rad/s beyond the limit 0.5")


def test_position_window() -> None:
    result = run(
        None,
        "duration_s=2",
        "reference.kind=constant",
        "reference.value=0.5",
        "safety.position_window=[-0.1, 0.1]",
    )
    assert result.stats.safe_stop and "outside the window" in result.stats.stop_reason
    assert result.stats.cycles == pytest.approx(200, abs=2)  # 0.1 rad at 0.5 rad/s


def test_slew_limit_acts_and_is_logged(tmp_path: Path) -> None:
    result = run(
        tmp_path,
        "duration_s=3",
        "reference.kind=steps",
        "reference.amplitude=0.2",
        "reference.period_s=1",
        "observer.kind=none",
        "sim.friction.kind=none",
        "safety.slew_limit=2.0",
    )
    assert result.stats.stop_reason == "completed"
    control = read_topic(tmp_path / "run.mcap", topics.CONTROL)
    steps = [abs(b["u"] - a["u"]) for a, b in itertools.pairwise(control)]
    assert max(steps) <= 2.0 * 1e-3 + 1e-9
    events = read_topic(tmp_path / "run.mcap", topics.EVENTS)
    assert any(e["kind"] == "limit" for e in events)


def test_faults_are_reproducible_from_the_seed() -> None:
    sets = ("duration_s=2", "sim.faults.drop_feedback=0.05", "sim.faults.corrupt_feedback=0.05")
    a = device(run(None, *sets, "sim.faults.seed=3")).faults.counts
    b = device(run(None, *sets, "sim.faults.seed=3")).faults.counts
    c = device(run(None, *sets, "sim.faults.seed=4")).faults.counts
    assert a == b and a != c


def test_the_last_command_of_every_run_disables_the_amplifier(tmp_path: Path) -> None:
    run(tmp_path, "duration_s=1", "sim.faults.amplifier_fault_at_s=0.5")
    frames = read_topic(tmp_path / "run.mcap", topics.CAN)
    last = [f for f in frames if f["id"] == 0x201][-1]
    values = load_protocol().command.unpack(bytes.fromhex(last["data"]))
    assert values is not None
    _counter, enable, _reset, command = values
    assert enable == 0 and command == 0.0


def test_a_stall_of_lost_cycles_is_no_encoder_jump() -> None:
    """The rig config simulated at 10 rad/s: the drive goes silent for 8 cycles (a stall),
    then answers again. Eight cycles of travel (80 mrad) against one period of velocity
    looked like a jump beyond safety.max_position_step (50 mrad); against the interval
    between the two samples, on the drive's clock, it is what the velocity explains."""
    config = load_config(
        config_dir() / "rig.yaml",
        [
            "backend=sim",
            "clock=lockstep",
            "can.interface=virtual",
            f"can.channel=test-{uuid.uuid4()}",
            "duration_s=3",
            "reference.kind=constant",
            "reference.value=10",
            "sim.faults.silent_at_s=2.0",
            "sim.faults.silent_for_s=0.008",
        ],
    )
    result = execute(config, None, record=False)
    assert device(result).faults.counts.silent_cycles == 8
    assert result.stats.lost_feedback == 8
    assert result.stats.stop_reason == "completed", result.stats.stop_reason
