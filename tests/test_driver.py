"""The CAN servo driver's contract, against a scripted device: matching, lost, late, stale and
garbled frames, the lifecycle, and random traffic that must not crash it.

As python-can re-runs its back-to-back tests on each interface, the contract runs over every
wire the driver meets: python-can's `virtual` bus, the lockstep wire (sim/wire.py) and, when
RTCTL_TEST_CAN_CHANNEL names one, a SocketCAN channel (vcan0 or a real bus with nothing else
answering)."""

from __future__ import annotations

import contextlib
import itertools
import math
import os
import uuid
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import can
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drivers.can_servo import CanServoDriver
from rtctl.config import CanConfig
from rtctl.core.hal import DriveState, Status
from rtctl.protocol.bus import bus_arguments, open_bus
from rtctl.protocol.codec import load_protocol

P = load_protocol()
REAL_BUS = os.environ.get("RTCTL_TEST_CAN_CHANNEL")
WIRES = [
    pytest.param(("virtual", None), id="virtual"),
    pytest.param(("lockstep", None), id="lockstep"),
    pytest.param(
        ("socketcan", REAL_BUS),
        id="socketcan",
        marks=[
            pytest.mark.realbus,
            pytest.mark.skipif(not REAL_BUS, reason="set RTCTL_TEST_CAN_CHANNEL (e.g. vcan0)"),
        ],
    ),
]


@dataclass
class ScriptedServo:
    """Answers SYNC the way a test asks: good, silent, stale, garbled, ..."""

    bus: can.BusABC
    mode: str = "good"
    counts: int = 1000
    velocity: float = 0.125
    extra: list[can.Message] = field(default_factory=list)  # sent before the answer
    commands: list[tuple[int, int, int, float]] = field(default_factory=list)
    held: list[can.Message] = field(default_factory=list)  # "late": sent one cycle later
    first_wait_s: float = 0.0  # a real bus delivers through the kernel: wait for the SYNC
    stamp_us: int = 0  # the drive's clock, SampleTime
    stamp_step_us: int = 1000  # how far it advances per SYNC

    def respond(self) -> None:
        msg = self.bus.recv(self.first_wait_s)
        while msg is not None:
            if msg.arbitration_id == P.sync.frame_id:
                self._answer(msg.data[0])
            elif msg.arbitration_id == P.command.frame_id:
                values = P.command.unpack(msg.data)
                assert values is not None
                self.commands.append(values)  # type: ignore[arg-type]
            msg = self.bus.recv(0.0)

    def _send(self, fid: int, data: bytes) -> None:
        self.bus.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False))

    def _answer(self, counter: int) -> None:
        for m in self.extra:
            self.bus.send(m)
        fb = P.feedback.pack(counter, self.counts, self.velocity)
        self.stamp_us += self.stamp_step_us
        st_ = P.status.pack(counter, 1, 0, 0.0, 0, 0, P.sample_stamp(self.stamp_us * 1e-6))
        if self.mode == "good":
            self._send(P.feedback.frame_id, fb)
            self._send(P.status.frame_id, st_)
        elif self.mode == "feedback-only":
            self._send(P.feedback.frame_id, fb)
        elif self.mode == "stale":
            self._send(P.feedback.frame_id, P.feedback.pack((counter - 1) & 0xFF, 0, 0.0))
            self._send(P.status.frame_id, st_)
        elif self.mode == "garbled":
            bad = bytearray(fb)
            bad[3] ^= 0x10
            self._send(P.feedback.frame_id, bytes(bad))
        elif self.mode == "short":
            self._send(P.feedback.frame_id, fb[:6])
        elif self.mode == "late":
            for m in self.held:
                self.bus.send(m)
            self.held = [
                can.Message(arbitration_id=P.feedback.frame_id, data=fb, is_extended_id=False)
            ]
        # "silent": nothing


@contextlib.contextmanager
def scripted_link(
    now: Callable[[], float] = lambda: 0.0,
    pumped: bool = True,
    wire: tuple[str, str | None] = ("virtual", None),
) -> Iterator[tuple[CanServoDriver, ScriptedServo]]:
    """A driver and a scripted servo on a fresh channel of `wire` (interface, channel); without
    `pumped` the servo never answers and the driver waits out its real deadline."""
    interface, channel = wire
    cfg = CanConfig(interface=interface, channel=channel or f"test-{uuid.uuid4()}")
    driver_bus, device_bus = open_bus(cfg), open_bus(cfg)
    servo = ScriptedServo(device_bus, first_wait_s=0.05 if interface == "socketcan" else 0.0)
    driver = CanServoDriver(
        driver_bus,
        P,
        counts_per_rev=4096,
        feedback_timeout_s=0.002,
        now=now,
        pump=servo.respond if pumped else None,
    )
    driver.configure()
    try:
        yield driver, servo
    finally:
        driver.shutdown()
        driver_bus.shutdown()
        device_bus.shutdown()


@pytest.fixture(params=WIRES)
def link(request: pytest.FixtureRequest) -> Iterator[tuple[CanServoDriver, ScriptedServo]]:
    with scripted_link(wire=request.param) as pair:
        yield pair


def test_matched_feedback_fills_the_measurement(link: tuple[CanServoDriver, ScriptedServo]) -> None:
    driver, _ = link
    assert driver.read() == Status.OK
    m = driver.measurement
    assert m.velocity == pytest.approx(0.125)
    assert m.position == pytest.approx(1000 * 2 * math.pi / 4096)
    assert m.drive_state == DriveState.ENABLED
    assert driver.counters.syncs == driver.counters.feedback == 1


@pytest.mark.parametrize(
    ("mode", "counter"),
    [
        ("silent", None),
        ("stale", "stale_frames"),
        ("garbled", "malformed_frames"),
        ("short", "malformed_frames"),
    ],
)
def test_bad_feedback_is_a_status_and_a_count(
    link: tuple[CanServoDriver, ScriptedServo], mode: str, counter: str | None
) -> None:
    driver, servo = link
    servo.mode = mode
    assert driver.read() == Status.NO_FEEDBACK
    if counter is not None:
        assert getattr(driver.counters, counter) >= 1
    assert driver.counters.syncs - driver.counters.feedback == 1  # one SYNC went unanswered
    servo.mode = "good"
    assert driver.read() == Status.OK  # and it recovers on the next good frame


def test_late_feedback_is_rejected_as_stale(link: tuple[CanServoDriver, ScriptedServo]) -> None:
    driver, servo = link
    servo.mode = "late"
    assert driver.read() == Status.NO_FEEDBACK  # nothing this cycle
    assert driver.read() == Status.NO_FEEDBACK  # last cycle's frame arrives: stale
    assert driver.counters.stale_frames == 1


def test_foreign_traffic_is_counted_and_ignored(link: tuple[CanServoDriver, ScriptedServo]) -> None:
    driver, servo = link
    servo.extra = [
        can.Message(arbitration_id=0x123, data=b"\x01\x02", is_extended_id=False),
        can.Message(arbitration_id=0x181, data=b"\x00" * 8, is_extended_id=True),
        can.Message(arbitration_id=0x181, is_remote_frame=True, is_extended_id=False),
        can.Message(is_error_frame=True),
    ]
    assert driver.read() == Status.OK
    assert driver.counters.unknown_frames == 3
    assert driver.counters.error_frames == 1


@settings(
    max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    frames=st.lists(
        st.tuples(st.integers(0, 0x7FF), st.binary(max_size=8), st.booleans()), max_size=12
    )
)
def test_random_traffic_never_raises(
    link: tuple[CanServoDriver, ScriptedServo], frames: list[tuple[int, bytes, bool]]
) -> None:
    driver, servo = link
    servo.extra = [
        can.Message(arbitration_id=fid, data=data, is_extended_id=ext) for fid, data, ext in frames
    ]
    status = driver.read()
    assert status in (Status.OK, Status.NO_FEEDBACK)
    assert math.isfinite(driver.measurement.velocity)


def test_without_a_pump_the_driver_waits_for_its_deadline() -> None:
    with scripted_link(pumped=False) as (driver, _):
        assert driver.read() == Status.NO_FEEDBACK


def test_commands_are_refused_while_inactive(link: tuple[CanServoDriver, ScriptedServo]) -> None:
    driver, servo = link
    assert driver.write(0.5) == Status.INACTIVE
    driver.read()
    assert servo.commands == []
    driver.activate()
    assert driver.write(0.5) == Status.OK
    driver.deactivate()
    assert driver.write(0.5) == Status.INACTIVE
    driver.read()
    (c1, en1, _, u1), (c2, en2, _, u2) = servo.commands
    assert (en1, u1) == (1, pytest.approx(0.5)) and (en2, u2) == (0, 0.0)
    assert c2 == (c1 + 1) & 0xFF  # the rolling counter advances per command


def test_non_finite_command_is_sent_as_zero(link: tuple[CanServoDriver, ScriptedServo]) -> None:
    driver, servo = link
    driver.activate()
    driver.write(float("nan"))
    driver.read()
    assert servo.commands[0][3] == 0.0


def test_position_unwraps_across_the_24_bit_wrap(
    link: tuple[CanServoDriver, ScriptedServo],
) -> None:
    driver, servo = link
    positions = []
    for counts in ((1 << 23) - 100, (1 << 23) - 1, -(1 << 23) + 50, -(1 << 23) + 400):
        servo.counts = counts
        assert driver.read() == Status.OK
        positions.append(driver.measurement.position)
    steps = [b - a for a, b in itertools.pairwise(positions)]
    rad = 2 * math.pi / 4096
    assert steps == pytest.approx([99 * rad, 51 * rad, 350 * rad])


def test_counts_and_the_interval_between_samples_on_the_drives_clock() -> None:
    clock = [0.0]
    with scripted_link(now=lambda: clock[0]) as (driver, servo):
        m = driver.measurement
        servo.stamp_step_us = 1250  # the drive's clock, not the controller's, times a sample
        assert driver.read() == Status.OK and m.sample_interval_s == 0.0  # the first
        servo.counts += 3
        clock[0] = 0.001
        driver.read()
        assert m.counts == 1003 and m.sample_interval_s == pytest.approx(1.25e-3)
        servo.stamp_us = (1 << 22) - 1300  # the next two stamps straddle the wrap (4.19 s)
        driver.read()
        clock[0] = 0.002
        driver.read()
        assert m.sample_interval_s == pytest.approx(1.25e-3)
        servo.mode = "feedback-only"  # no status, no stamp: the SYNCs' interval stands in
        clock[0] = 0.0035
        driver.read()
        assert m.sample_interval_s == pytest.approx(0.0015)
        servo.mode = "good"
        clock[0] = 0.0045
        driver.read()
        assert m.sample_interval_s == pytest.approx(0.001)  # one stamp missing: SYNCs again


def test_shutdown_is_idempotent(link: tuple[CanServoDriver, ScriptedServo]) -> None:
    driver, _ = link
    driver.shutdown()
    driver.shutdown()
    assert driver.read() == Status.INACTIVE


def test_bus_arguments_are_explicit() -> None:
    sock = bus_arguments(CanConfig(interface="socketcan", channel="can0"))
    assert sock == {
        "interface": "socketcan",
        "channel": "can0",
        "ignore_config": True,
        "receive_own_messages": False,
    }  # bitrate is set with `ip link`
    pcan = bus_arguments(CanConfig(interface="pcan", channel="PCAN_USBBUS1", bitrate=500000))
    assert pcan["bitrate"] == 500000 and pcan["ignore_config"] is True


def test_user_can_config_does_not_leak_in(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CAN_INTERFACE", "socketcan")
    monkeypatch.setenv("CAN_CHANNEL", "can9")
    bus = open_bus(CanConfig(channel=f"test-{uuid.uuid4()}"))
    try:
        assert bus.channel_info.startswith("Virtual bus channel")  # not socketcan can9
    finally:
        bus.shutdown()


@pytest.mark.realbus
@pytest.mark.skipif(not REAL_BUS, reason="set RTCTL_TEST_CAN_CHANNEL (e.g. vcan0) to run")
def test_driver_and_sim_device_over_socketcan() -> None:
    """The same closed loop as on the virtual bus, on a SocketCAN channel (vcan0 or a real
    bus with nothing else answering), with the device in its own thread."""
    from rtctl.app.run import execute
    from rtctl.config import load_config

    config = load_config(
        overrides=[
            "can.interface=socketcan",
            f"can.channel={REAL_BUS}",
            "clock=realtime",
            "duration_s=2",
        ]
    )
    result = execute(config, None, record=False)
    assert result.stats.stop_reason == "completed"
    assert result.stats.lost_feedback < 0.01 * result.stats.cycles


def test_no_command_on_a_stale_amplifier_status(link: tuple[CanServoDriver, ScriptedServo]) -> None:
    """Feedback arrived but this cycle's status did not: the amplifier may have faulted since
    the last status, so the command goes out as zero."""
    driver, servo = link
    driver.activate()
    assert driver.read() == Status.OK
    driver.write(0.4)
    servo.mode = "feedback-only"
    assert driver.read() == Status.OK
    driver.write(0.4)
    servo.mode = "good"
    driver.read()
    assert [c[3] for c in servo.commands] == [pytest.approx(0.4), 0.0]
    assert driver.counters.held_until_enabled == 1
