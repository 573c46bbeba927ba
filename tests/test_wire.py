"""The lockstep wire (sim/wire.py): a python-can interface with the semantics the driver and
the simulated rig rely on, and runs over it identical to runs over python-can's virtual bus."""

from __future__ import annotations

import uuid
from collections.abc import Iterator
from pathlib import Path

import can
import pytest

from rtctl.app.backends import simulated_bus
from rtctl.config import load_config
from rtctl.errors import ConfigError
from rtctl.telemetry import topics
from rtctl.telemetry.mcap_format import iter_messages
from sim.wire import LockstepBus
from tests.conftest import run


@pytest.fixture
def channel() -> Iterator[str]:
    yield f"wire-{uuid.uuid4()}"


def frame(fid: int, data: bytes | bytearray = b"\x01\x02") -> can.Message:
    return can.Message(arbitration_id=fid, is_extended_id=False, data=data)


def test_python_can_opens_it_by_name(channel: str) -> None:
    with can.Bus(interface="lockstep", channel=channel, ignore_config=True) as bus:
        assert isinstance(bus, LockstepBus)


def test_frames_reach_every_other_bus_in_order_and_not_the_sender(channel: str) -> None:
    a, b, c = (LockstepBus(channel) for _ in range(3))
    try:
        for fid in (1, 2, 3):
            a.send(frame(fid))
        for bus in (b, c):
            got = [bus.recv(0.0) for _ in range(3)]
            assert [m.arbitration_id for m in got if m is not None] == [1, 2, 3]
            assert all(m is not None and m.is_rx and m.channel == channel for m in got)
            assert bus.recv(0.0) is None
        assert a.recv(0.0) is None
    finally:
        for bus in (a, b, c):
            bus.shutdown()


def test_receive_own_messages_reflects_as_transmitted(channel: str) -> None:
    with LockstepBus(channel, receive_own_messages=True) as a:
        a.send(frame(7))
        own = a.recv(0.0)
        assert own is not None and own.arbitration_id == 7 and not own.is_rx


def test_each_receiver_gets_a_snapshot_the_sender_cannot_change(channel: str) -> None:
    """Senders reuse and refill their frames; what was sent must stay what was received."""
    with LockstepBus(channel) as a, LockstepBus(channel) as b, LockstepBus(channel) as c:
        payload = bytearray(b"\x10\x20\x30")
        sent = frame(5, payload)
        a.send(sent)
        payload[0] = 0xFF
        sent.arbitration_id = 6
        got_b, got_c = b.recv(0.0), c.recv(0.0)
        assert got_b is not None and got_c is not None
        assert got_b.arbitration_id == 5 and bytes(got_b.data) == b"\x10\x20\x30"
        got_b.data[1] = 0  # one receiver's copy is not another's
        assert bytes(got_c.data) == b"\x10\x20\x30"
        assert got_b.dlc == 3 and not got_b.is_extended_id


def test_every_slot_of_a_frame_arrives(channel: str) -> None:
    """The wire copies a frame slot by slot, not through Message's constructor: a slot a later
    python-can adds, or one the copy forgets, would arrive unset."""
    slots = [s for s in can.Message.__slots__ if not s.startswith("__")]
    with LockstepBus(channel) as a, LockstepBus(channel) as b:
        sent = can.Message(
            timestamp=1.0,
            arbitration_id=0x123,
            is_extended_id=False,
            data=b"\x01\x02",
            is_fd=True,
            bitrate_switch=True,
            error_state_indicator=True,
        )
        a.send(sent)
        got = b.recv(0.0)
        assert got is not None
        for slot in slots:
            getattr(got, slot)  # set: an unset slot raises AttributeError
        differ = {s for s in slots if getattr(got, s) != getattr(sent, s)}
        assert differ == {"timestamp", "channel"}  # stamped and named by the wire
        assert got.is_rx and got.channel == channel and got.timestamp > 1.0


def test_flags_cross_the_wire(channel: str) -> None:
    with LockstepBus(channel) as a, LockstepBus(channel) as b:
        a.send(can.Message(is_error_frame=True))
        a.send(
            can.Message(arbitration_id=0x1ABCDE, is_extended_id=True, is_remote_frame=True, dlc=4)
        )
        error, remote = b.recv(0.0), b.recv(0.0)
        assert error is not None and error.is_error_frame
        assert remote is not None and remote.is_remote_frame and remote.is_extended_id
        assert remote.dlc == 4 and remote.arbitration_id == 0x1ABCDE


def test_receive_filters_apply(channel: str) -> None:
    with LockstepBus(channel) as a, LockstepBus(channel) as b:
        b.set_filters([{"can_id": 0x181, "can_mask": 0x7FF, "extended": False}])
        for fid in (0x080, 0x181, 0x201, 0x181):
            a.send(frame(fid))
        assert [m.arbitration_id for m in iter(lambda: b.recv(0.0), None)] == [0x181, 0x181]


def test_a_bounded_queue_drops_the_oldest(channel: str) -> None:
    with LockstepBus(channel) as a, LockstepBus(channel, rx_queue_size=2) as b:
        for fid in (1, 2, 3):
            a.send(frame(fid))
        assert [m.arbitration_id for m in iter(lambda: b.recv(0.0), None)] == [2, 3]


def test_channels_are_separate_and_closed_buses_refuse(channel: str) -> None:
    a = LockstepBus(channel)
    other = LockstepBus(channel + "-other")
    try:
        a.send(frame(1))
        assert other.recv(0.0) is None
    finally:
        other.shutdown()
    a.shutdown()
    with pytest.raises(can.CanOperationError):
        a.send(frame(1))
    with pytest.raises(can.CanOperationError):
        a.recv(0.0)
    a.shutdown()  # twice is harmless


def test_the_sim_backend_picks_the_wire_only_in_lockstep_on_virtual() -> None:
    def interface(*overrides: str) -> str:
        config = load_config(None, list(overrides))
        lockstep = config.clock == "lockstep"
        return simulated_bus(config.can, lockstep, config.sim.wire).interface

    assert interface() == "lockstep"
    assert interface("sim.wire=virtual") == "virtual"
    assert interface("clock=realtime") == "virtual"
    assert interface("can.interface=socketcan", "can.channel=vcan0") == "socketcan"


def test_the_wire_refuses_real_time() -> None:
    with pytest.raises(ConfigError) as err:
        load_config(None, ["can.interface=lockstep", "clock=realtime"])
    assert "can.interface" in str(err.value) and "lockstep" in str(err.value)


def test_runs_over_the_wire_and_over_python_cans_virtual_bus_are_identical(
    tmp_path: Path,
) -> None:
    """The wire is transport only: every frame, every control row and every plant row of a
    run with faults injected (drops, delays, duplicates, corruption, error frames) is the same
    bit for bit on either bus."""
    faults = (
        "sim.faults.seed=3",
        "sim.faults.drop_feedback=0.02",
        "sim.faults.delay_feedback=0.02",
        "sim.faults.duplicate_feedback=0.02",
        "sim.faults.corrupt_feedback=0.02",
        "sim.faults.error_frames=0.02",
    )
    wire = run(tmp_path, "duration_s=2", *faults, name="wire.mcap")
    virtual = run(tmp_path, "duration_s=2", "sim.wire=virtual", *faults, name="virtual.mcap")
    assert wire.stats.sum_sq_error == virtual.stats.sum_sq_error
    assert wire.link == virtual.link
    assert wire.link.stale_frames > 0 and wire.link.malformed_frames > 0
    assert wire.link.duplicate_frames > 0 and wire.link.error_frames > 0
    deterministic = [topics.CONTROL, topics.PLANT, topics.CAN]
    a = [m[:3] for m in iter_messages(tmp_path / "wire.mcap", deterministic)]
    b = [m[:3] for m in iter_messages(tmp_path / "virtual.mcap", deterministic)]
    assert len(a) > 10_000
    assert sorted(a) == sorted(b)  # the recorder interleaves topics as it drains them
