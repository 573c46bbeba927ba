"""The DBC-compiled codec: round trips, agreement with cantools, integrity checks."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import cantools
import pytest
from hypothesis import given
from hypothesis import strategies as st

from rtctl.config import load_config
from rtctl.errors import ConfigError, ProtocolError
from rtctl.protocol.busload import bus_load, frame_bits, traffic_of
from rtctl.protocol.codec import FrameLayout, SignalLayout, default_dbc_path, load_protocol
from rtctl.protocol.crc import crc8_j1850

PROTOCOL = load_protocol()
DB = cantools.database.load_file(str(default_dbc_path()))
FRAMES = list(PROTOCOL.frames.values())


def test_crc8_j1850_check_value() -> None:
    assert crc8_j1850(b"123456789") == 0x4B  # the catalogued check value of CRC-8/SAE-J1850


def _values(frame: FrameLayout) -> st.SearchStrategy[tuple[float, ...]]:
    parts = []
    for s in frame.signals:
        lo, hi = s.raw_min, s.raw_max
        if s.integer:
            parts.append(st.integers(lo, hi))
        else:
            parts.append(st.floats(lo * s.scale + s.offset, hi * s.scale + s.offset))
    return st.tuples(*parts)


@pytest.mark.parametrize("frame", FRAMES, ids=lambda f: f.name)
@given(data=st.data())
def test_round_trip_within_resolution(frame: FrameLayout, data: st.DataObject) -> None:
    values = data.draw(_values(frame))
    decoded = frame.unpack(frame.pack(*values))
    assert decoded is not None
    for s, v, d in zip(frame.signals, values, decoded, strict=True):
        assert abs(d - v) <= s.scale / 2 * (1 + 1e-9), s.name


@pytest.mark.parametrize("frame", FRAMES, ids=lambda f: f.name)
@given(data=st.data())
def test_agrees_with_cantools(frame: FrameLayout, data: st.DataObject) -> None:
    values = data.draw(_values(frame))
    ours = frame.pack(*values)
    decoded = DB.decode_message(frame.frame_id, ours, scaling=True, decode_choices=False)
    expected = dict(zip(frame.names, frame.unpack(ours) or (), strict=True))
    for name, value in expected.items():
        assert decoded[name] == pytest.approx(value, abs=1e-12), name
    signals = {name: decoded[name] for name in decoded}
    assert DB.encode_message(frame.frame_id, signals, scaling=True) == ours


@pytest.mark.parametrize("frame", [f for f in FRAMES if f.has_checksum], ids=lambda f: f.name)
@given(data=st.data())
def test_table_checksum_is_crc8_over_id_and_payload(
    frame: FrameLayout, data: st.DataObject
) -> None:
    """The codecs compute the CRC from the packed integer with chunk tables; it must be the
    plain byte-by-byte CRC-8/SAE-J1850 over the id (low, high) and the payload."""
    packed = frame.pack(*data.draw(_values(frame)))
    fid = frame.frame_id
    assert packed[-1] == crc8_j1850(bytes((fid & 0xFF, fid >> 8)) + packed[:-1])


OFFSET_DBC = """VERSION ""
BU_: A B
BO_ 291 Odd: 5 A
 SG_ Temperature : 0|10@1- (0.5,-40) [-296|215.5] "degC" B
 SG_ Level : 10|14@1+ (0.01,2.5) [2.5|166.33] "" B
 SG_ Mode : 24|3@1+ (1,0) [0|7] "" B
 SG_ Checksum : 32|8@1+ (1,0) [0|255] "" B
"""


@given(data=st.data())
def test_offsets_and_odd_lengths_agree_with_cantools(data: st.DataObject) -> None:
    """The shipped DBC has no offsets and only 8-byte checked frames; a 5-byte frame with
    offset signals exercises the other branches of the code generator."""
    from rtctl.protocol.codec import _layout_from_cantools

    db = cantools.database.load_string(OFFSET_DBC, database_format="dbc")
    msg = db.get_message_by_name("Odd")
    frame = _layout_from_cantools(msg)
    values = data.draw(_values(frame))
    ours = frame.pack(*values)
    assert ours[-1] == crc8_j1850(bytes((291 & 0xFF, 291 >> 8)) + ours[:-1])
    decoded = db.decode_message(msg.frame_id, ours, scaling=True, decode_choices=False)
    unpacked = frame.unpack(ours)
    assert unpacked is not None
    for name, value in zip(frame.names, unpacked, strict=True):
        assert decoded[name] == pytest.approx(value, abs=1e-9), name
    assert db.encode_message(msg.frame_id, dict(decoded), scaling=True) == ours
    for v, d, sig in zip(values, unpacked, frame.signals, strict=True):
        assert abs(d - v) <= sig.scale / 2 * (1 + 1e-9), sig.name


@pytest.mark.parametrize("frame", [f for f in FRAMES if f.has_checksum], ids=lambda f: f.name)
def test_every_single_bit_error_is_caught(frame: FrameLayout) -> None:
    good = frame.pack(*[1] * len(frame.signals))
    assert frame.unpack(good) is not None
    for bit in range(8 * len(good)):
        bad = bytearray(good)
        bad[bit // 8] ^= 1 << (bit % 8)
        assert frame.unpack(bytes(bad)) is None, bit


def test_checksum_covers_the_frame_id() -> None:
    fb = PROTOCOL.feedback
    data = fb.pack(1, 2, 0.5)
    other = FrameLayout(
        "Other",
        fb.frame_id + 1,
        fb.length,
        [*fb.signals, SignalLayout("Checksum", 56, 8, False, 1.0, 0.0, True)],
    )
    assert other.unpack(data) is None


def test_wrong_length_is_rejected() -> None:
    data = PROTOCOL.command.pack(1, 1, 0, 0.25)
    assert PROTOCOL.command.unpack(data[:-1]) is None
    assert PROTOCOL.command.unpack(data + b"\0") is None


def test_pack_saturates_out_of_range_values() -> None:
    decoded = PROTOCOL.command.unpack(PROTOCOL.command.pack(1, 1, 0, 1e9))
    assert decoded is not None
    assert decoded[3] == pytest.approx(((1 << 23) - 1) * 2e-6)


def test_resolutions_are_fine_enough_for_the_paper() -> None:
    """Quantisation noise must not move the paper's mse (~1.7e-6) by 1 %: q²/12 ≪ 1.7e-8."""
    velocity = PROTOCOL.feedback.signals[PROTOCOL.feedback.index("Velocity")]
    command = PROTOCOL.command.signals[PROTOCOL.command.index("Command")]
    assert velocity.scale**2 / 12 < 1.7e-8 * 1e-3
    assert command.scale <= 2e-6
    # ranges cover the srv02 at full voltage (~22 rad/s at 12 V) and its ±12 V command
    assert velocity.raw_max * velocity.scale > 80.0
    assert command.raw_max * command.scale > 12.0


def _edited_dbc(tmp_path: Path, old: str, new: str) -> str:
    text = default_dbc_path().read_text()
    assert old in text
    path = tmp_path / "edited.dbc"
    path.write_text(text.replace(old, new))
    return str(path)


def test_missing_message_is_a_protocol_error(tmp_path: Path) -> None:
    path = _edited_dbc(tmp_path, "AmplifierStatus: 8", "AmpStatus: 8")
    with pytest.raises(ProtocolError, match="no message AmplifierStatus"):
        load_protocol(path)


def test_renamed_signal_is_a_protocol_error(tmp_path: Path) -> None:
    path = _edited_dbc(tmp_path, "SG_ Command :", "SG_ Torque :")
    with pytest.raises(ProtocolError, match="AmplifierCommand signals"):
        load_protocol(path)


def test_big_endian_signal_is_refused(tmp_path: Path) -> None:
    path = _edited_dbc(tmp_path, "SG_ Velocity : 32|24@1-", "SG_ Velocity : 39|24@0-")
    with pytest.raises(ProtocolError, match="little-endian"):
        load_protocol(path)


def test_unreadable_dbc_is_a_protocol_error(tmp_path: Path) -> None:
    with pytest.raises(ProtocolError, match="cannot load"):
        load_protocol(str(tmp_path / "nope.dbc"))


def test_frame_bits_closed_form() -> None:
    # Davis et al. (2007), "CAN schedulability analysis refuted, revisited and revised": a
    # base frame of n bytes is 47 + 8n bits, and worst-case stuffing makes it
    # 47 + 8n + floor((34 + 8n - 1) / 4): 111 and 135 bits for 8 bytes, 47 and 55 for none.
    assert frame_bits(8, worst_case=False) == 111
    assert frame_bits(8, worst_case=True) == 135
    assert frame_bits(0, worst_case=False) == 47
    assert frame_bits(0, worst_case=True) == 55


def test_bus_load_scales_with_rate() -> None:
    one = bus_load(1000.0, 1_000_000)
    two = bus_load(2000.0, 1_000_000)
    # per cycle: three 8-byte frames and a 1-byte SYNC, plus the controller's 2-byte and the
    # servo's 3-byte heartbeat every heartbeat period (the DBC's 100 ms)
    p = load_protocol()
    beats_bits_per_s = (63 + 71) / p.heartbeat_period_s
    assert one.nominal == pytest.approx((1000 * (3 * 111 + 55) + beats_bits_per_s) / 1e6)
    assert two.worst_case > one.worst_case
    assert bus_load(one.max_rate_hz, 1_000_000).worst_case == pytest.approx(1.0)


def test_the_protocols_constants_come_from_the_dbc() -> None:
    """What the driver, the rig device, the bus load and the analysis share, read once from
    the DBC: the position wrap from the Position signal's width, the heartbeat period from
    GenMsgCycleTime, the frame lengths from the messages."""
    db = cantools.database.load_file(str(default_dbc_path()))
    p = load_protocol()
    position = db.get_message_by_name("EncoderFeedback").get_signal_by_name("Position")
    assert p.position_wrap == 2**position.length
    assert p.heartbeat_period_s == db.get_message_by_name("ServoHeartbeat").cycle_time / 1000
    assert p.lengths == {m.frame_id: m.length for m in db.messages}
    assert [f.name for f in p.cycle_frames] == [
        "Sync",
        "EncoderFeedback",
        "AmplifierStatus",
        "AmplifierCommand",
    ]


def test_a_dbc_without_the_heartbeat_period_is_refused(tmp_path: Path) -> None:
    path = _edited_dbc(tmp_path, 'BA_ "GenMsgCycleTime" BO_ 1794 100;', "")
    with pytest.raises(ProtocolError, match="ServoHeartbeat has no GenMsgCycleTime"):
        load_protocol(path)


@given(st.integers(-(2**40), 2**40), st.integers(-(2**22), 2**22))
def test_wrap_and_unwrap_recover_any_step_under_half_the_wrap(counts: int, step: int) -> None:
    p = load_protocol()
    before, after = p.wrap(counts), p.wrap(counts + step)
    half = p.position_wrap // 2
    assert -half <= before < half  # what the signed Position signal can carry
    assert p.unwrap(after, before) == step


def test_the_generated_codec_module_is_what_the_dbc_generates() -> None:
    """rtctl/protocol/testbed_codecs.py is regenerated whenever the DBC changes."""
    from rtctl.protocol.generate import MODULE, module_source

    assert MODULE.with_suffix(".py").read_text() == module_source(PROTOCOL), (
        "the DBC changed: run python -m rtctl.protocol.generate"
    )


def test_the_shipped_frames_use_the_generated_module_and_others_their_own_codec() -> None:
    from rtctl.protocol import testbed_codecs

    assert PROTOCOL.feedback.pack is testbed_codecs.pack_EncoderFeedback
    assert PROTOCOL.status.unpack is testbed_codecs.unpack_AmplifierStatus
    fb = PROTOCOL.feedback
    # The same frame with a coarser velocity: not the generated codec, and it says so in bytes.
    coarser = [
        s if s.name != "Velocity" else dataclasses.replace(s, scale=1e-4) for s in fb.signals
    ]
    other = FrameLayout(
        fb.name,
        fb.frame_id,
        fb.length,
        [*coarser, SignalLayout("Checksum", 56, 8, False, 1.0, 0.0, True)],
    )
    assert other.fingerprint != fb.fingerprint
    assert other.pack is not fb.pack
    assert other.unpack(other.pack(1, 2, 0.5)) == (1, 2, 0.5)
    assert fb.unpack(other.pack(1, 2, 0.5)) == (1, 2, 0.05)


def test_the_cia402_cycle_load_is_its_frames_sum() -> None:
    """The default CiA 402 cycle: SYNC (0 B), the RPDO (controlword + target torque, 4 B), TPDO1
    (statusword, position, torque: 8 B) and TPDO2 (velocity, error code: 6 B); both 1-byte
    heartbeats at their periods. Worst case, bit by bit: 55 + 95 + 135 + 115 = 400 bits a
    cycle, 65 bits a heartbeat."""
    config = load_config(None, ["protocol=cia402"])
    traffic = traffic_of(config)
    assert [f.payload for f in traffic.cycle] == [0, 4, 8, 6]
    assert traffic.cycle_bits(True) == 400
    beats = 65 / 0.1 + 65 / 0.02
    assert traffic.periodic_bits_per_s(True) == pytest.approx(beats)
    load = bus_load(1000.0, 1_000_000, traffic)
    assert load.worst_case == pytest.approx((1000 * 400 + beats) / 1e6)
    assert load.max_rate_hz == pytest.approx((1e6 - beats) / 400)
    assert load.max_rate_within(0.3, traffic, 1_000_000) == pytest.approx((3e5 - beats) / 400)


def test_a_cia402_cycle_over_max_bus_load_is_refused_with_its_arithmetic() -> None:
    from rtctl.app import preflight

    config = load_config(None, ["protocol=cia402", "can.max_bus_load=0.3"])
    with pytest.raises(ConfigError) as err:
        preflight.check(config)
    text = str(err.value)
    assert text.startswith("config: rate_hz: expected a rate whose worst-case bus load is within ")
    assert "at most 740 Hz" in text
    assert "SYNC 0 B + RPDO1 4 B + TPDO1 8 B + TPDO2 6 B = 400 bits worst case" in text
    assert "= 40.4 % of 1000000 bit/s" in text
    preflight.check(load_config(None, ["protocol=cia402", "can.max_bus_load=0.5"]))
    # the testbed protocol's cycle is heavier: the same limit refuses it at a lower rate
    with pytest.raises(ConfigError, match="testbed cycle"):
        preflight.check(load_config(None, ["can.max_bus_load=0.4"]))


def test_a_pdo_over_64_bits_is_refused_naming_it() -> None:
    from rtctl.app import preflight

    layout = "cia402.tpdos=[[statusword,position,velocity,torque],[error_code]]"
    config = load_config(None, ["protocol=cia402", layout])
    with pytest.raises(ConfigError) as err:
        preflight.check(config)
    assert str(err.value).startswith("config: cia402.tpdos[0]: expected objects of 64 bits at most")
    assert "these take 96" in str(err.value)
