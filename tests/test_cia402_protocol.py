"""CiA 402's tables as rtctl/protocol/cia402.py holds them, against the standard's own
statements: every state's statusword decodes back to it, every transition of the drive's
state machine, the master's walk to operation enabled, PDO codecs round trip."""

from __future__ import annotations

import struct

import pytest
from hypothesis import given
from hypothesis import strategies as st

from rtctl.errors import ProtocolError
from rtctl.protocol import cia402 as co

State, Command = co.State, co.Command


@pytest.mark.parametrize("state", list(State))
def test_each_states_statusword_decodes_to_it_whatever_the_free_bits(state: co.State) -> None:
    word = co.STATUSWORD[state]
    assert co.state_of(word) is state
    # bits 7..15 (warning, remote, target reached, limits, mode bits) never change the state
    for extra in (co.SW_WARNING, co.SW_REMOTE, co.SW_INTERNAL_LIMIT, co.SW_FOLLOWS_COMMAND):
        assert co.state_of(word | extra) is state


def test_the_statusword_table_of_the_standard() -> None:
    # (mask, value) pairs of CiA 402, written out: a statusword with exactly these bits
    assert co.state_of(0x0000) is State.NOT_READY_TO_SWITCH_ON
    assert co.state_of(0x0040) is State.SWITCH_ON_DISABLED
    assert co.state_of(0x0021) is State.READY_TO_SWITCH_ON
    assert co.state_of(0x0023) is State.SWITCHED_ON
    assert co.state_of(0x0027) is State.OPERATION_ENABLED
    assert co.state_of(0x0007) is State.QUICK_STOP_ACTIVE
    assert co.state_of(0x000F) is State.FAULT_REACTION_ACTIVE
    assert co.state_of(0x0008) is State.FAULT


@given(st.integers(0, 0xFFFF))
def test_any_statusword_names_some_state(word: int) -> None:
    assert co.state_of(word) in State


@pytest.mark.parametrize(
    ("word", "command"),
    [
        (0x0000, Command.DISABLE_VOLTAGE),
        (0x0002, Command.QUICK_STOP),
        (0x0006, Command.SHUTDOWN),
        (0x0007, Command.SWITCH_ON),
        (0x000F, Command.ENABLE_OPERATION),
        (0x0080, Command.DISABLE_VOLTAGE),  # fault reset is an edge of bit 7, the rest disables
        (0x010F, Command.ENABLE_OPERATION),  # halt does not change the command
        (0x000B, Command.QUICK_STOP),  # x01x whatever bits 0 and 3 say
        (0x000D, Command.DISABLE_VOLTAGE),  # xx0x
    ],
)
def test_controlword_commands(word: int, command: co.Command) -> None:
    assert co.command_of(word) is command


def test_the_master_walks_the_drive_to_operation_enabled_one_step_a_command() -> None:
    state = State.SWITCH_ON_DISABLED
    path = [state]
    for _ in range(5):
        state = co.step(state, co.TOWARD_ENABLED[state])
        path.append(state)
    assert path[:4] == [
        State.SWITCH_ON_DISABLED,
        State.READY_TO_SWITCH_ON,
        State.SWITCHED_ON,
        State.OPERATION_ENABLED,
    ]
    assert set(path[3:]) == {State.OPERATION_ENABLED}  # and stays there


def test_disable_voltage_and_quick_stop_leave_every_powered_state() -> None:
    for state in (State.READY_TO_SWITCH_ON, State.SWITCHED_ON, State.OPERATION_ENABLED):
        assert co.step(state, Command.DISABLE_VOLTAGE) is State.SWITCH_ON_DISABLED
    assert co.step(State.OPERATION_ENABLED, Command.QUICK_STOP) is State.QUICK_STOP_ACTIVE
    assert co.step(State.SWITCHED_ON, Command.QUICK_STOP) is State.SWITCH_ON_DISABLED
    assert co.step(State.QUICK_STOP_ACTIVE, Command.DISABLE_VOLTAGE) is State.SWITCH_ON_DISABLED


def test_no_command_leaves_fault_and_the_master_never_pushes_a_stopped_drive_on() -> None:
    for command in Command:
        assert co.step(State.FAULT, command) is State.FAULT  # only a reset edge does
    # from quick stop active, fault and fault reaction the master sends a disabling word
    for state in (State.QUICK_STOP_ACTIVE, State.FAULT, State.FAULT_REACTION_ACTIVE):
        assert not co.TOWARD_ENABLED[state] & 0x02


def test_pdo_codecs_round_trip_in_little_endian_by_the_mapping() -> None:
    entries = tuple(co.OBJECTS[n].entry for n in ("statusword", "position", "torque"))
    assert entries == (0x60410010, 0x60640020, 0x60770010)
    codec = co.PdoCodec(0x181, entries)
    assert codec.length == 8 and codec.names == ("statusword", "position", "torque")
    data = codec.pack(0x0637, -123456, -250)
    assert data == struct.pack("<Hih", 0x0637, -123456, -250)
    assert codec.unpack(data) == (0x0637, -123456, -250)
    assert codec.unpack(data[:7]) is None and codec.unpack(data + b"\0") is None


def test_a_pdo_of_unknown_or_too_many_objects_is_refused() -> None:
    with pytest.raises(ProtocolError, match="none of rtctl's"):
        co.PdoCodec(0x181, (0x60410010, 0x20000020))
    too_long = tuple(co.OBJECTS[n].entry for n in ("position", "velocity", "statusword"))
    with pytest.raises(ProtocolError, match="more than 64"):
        co.PdoCodec(0x181, too_long)


def test_emergency_frames_decode_and_name_their_error() -> None:
    frame = co.emergency_frame(0x8130, 0x11, b"\x01\x02")
    emcy = co.emergency(frame)
    assert emcy == co.Emergency(0x8130, 0x11, b"\x01\x02\x00\x00\x00")
    assert "0x8130 (life guard error or heartbeat error)" in emcy.text()
    assert co.emergency(frame[:7]) is None
    assert co.describe_error(0x2310) == "0x2310 (continuous over current)"
    assert co.describe_error(0xFF42) == "0xFF42 (manufacturer specific)"  # by its group
    assert co.describe_error(0x2311) == "0x2311"  # none CiA 301 names
    assert co.describe_abort(0x06040041).endswith("(object cannot be mapped to the PDO)")


@pytest.mark.parametrize(
    ("seconds", "expected"),
    [(1e-3, (1, -3)), (2e-3, (2, -3)), (250e-6, (25, -5)), (0.1, (100, -3))],
)
def test_interpolation_periods_are_exact_in_whole_units(
    seconds: float, expected: tuple[int, int]
) -> None:
    value, index = co.interpolation_period(seconds)
    assert (value, index) == expected and value * 10.0**index == pytest.approx(seconds)


def test_supported_modes_name_cst_by_bit_9() -> None:
    assert co.supported_modes(0x380) == [8, 9, 10]
    assert co.MODE_CST not in co.supported_modes(0x001F0065)  # Technosoft iPOS v1.04
    assert co.MODE_CST in co.supported_modes(0x03CD)  # Yiyou EuServo
