"""The simulated amplifier's lifecycle and its command checks, frame by frame."""

from __future__ import annotations

import dataclasses
import math
import uuid
from collections.abc import Iterator
from pathlib import Path

import can
import numpy as np
import pytest

from rtctl.config import CanConfig, FaultsConfig, PlantConfig
from rtctl.core.plant import Plant
from rtctl.core.plant_model import plant_parameters
from rtctl.friction.models import NoFriction
from rtctl.protocol.bus import open_bus
from rtctl.protocol.codec import (
    AMP_DISABLED,
    AMP_ENABLED,
    AMP_FAULT,
    FAULT_COMMAND_TIMEOUT,
    load_protocol,
)
from rtctl.telemetry import topics
from rtctl.telemetry.mcap_format import read_topic
from sim.rig_device import DeviceSettings, SimRigDevice
from tests.conftest import run

P = load_protocol()


class Harness:
    def __init__(self, controller: can.BusABC, device: SimRigDevice, clock: list[float]):
        self.controller, self.device, self.clock = controller, device, clock
        self.counter = 0

    def command(
        self,
        u: float,
        enable: bool = True,
        reset: bool = False,
        counter: int | None = None,
        data: bytes | None = None,
    ) -> None:
        if counter is None:
            self.counter = (self.counter + 1) & 0xFF
            counter = self.counter
        payload = data if data is not None else P.command.pack(counter, int(enable), int(reset), u)
        self.controller.send(
            can.Message(arbitration_id=P.command.frame_id, data=payload, is_extended_id=False)
        )
        self.device.service()

    def sync(self, dt: float = 1e-3) -> tuple[int, int, float]:
        """Advance the clock, send SYNC; return the status (state, fault code, applied)."""
        self.clock[0] += dt
        self.controller.send(
            can.Message(arbitration_id=P.sync.frame_id, data=b"\x01", is_extended_id=False)
        )
        self.device.service()
        state = None
        msg = self.controller.recv(0.0)
        while msg is not None:
            if msg.arbitration_id == P.status.frame_id:
                values = P.status.unpack(msg.data)
                assert values is not None
                state = (values[1], values[2], values[3])
            msg = self.controller.recv(0.0)
        assert state is not None
        return state


def _rig(**settings_changes: object) -> Iterator[Harness]:
    cfg = CanConfig(channel=f"test-{uuid.uuid4()}")
    controller, device_bus = open_bus(cfg), open_bus(cfg)
    clock = [0.0]
    plant = Plant(plant_parameters(PlantConfig()), NoFriction())
    settings = DeviceSettings(
        period_s=1e-3,
        substeps=1,
        amplifier_limit=1.0,
        command_timeout_s=0.01,
        counts_per_rev=4096,
        velocity_mode="ideal",
        lockstep=True,
        faults=FaultsConfig(),
    )
    settings = dataclasses.replace(settings, **settings_changes)  # type: ignore[arg-type]
    device = SimRigDevice(device_bus, P, plant, settings, lambda: clock[0])
    yield Harness(controller, device, clock)
    controller.shutdown()
    device_bus.shutdown()


@pytest.fixture
def rig() -> Iterator[Harness]:
    yield from _rig()


def test_a_command_step_rounds_what_the_amplifier_applies() -> None:
    """sim.amplifier.command_step: the testbed's command as coarse as a CiA 402 drive's per
    mille, to tell how much of a difference between the protocols that is."""
    for rig in _rig(command_step=0.001):
        rig.command(0.0)
        rig.sync()
        for command, applied in ((0.0004, 0.0), (0.0006, 0.001), (-0.0126, -0.013), (0.5, 0.5)):
            rig.command(command)
            assert rig.sync()[2] == pytest.approx(applied, abs=1e-9)


def test_apply_at_sync_acts_one_period_later_as_a_synchronous_drive() -> None:
    """sim.amplifier.apply_at_sync: a command received after SYNC k moves the plant from SYNC
    k+1 on; by default it acts on arrival, over the period that ends at SYNC k+1."""
    moved = {}
    for at_sync in (False, True):
        for rig in _rig(apply_at_sync=at_sync):
            rig.command(0.0)
            rig.sync()
            rig.command(0.5)
            rig.sync()
            first = rig.device.plant.velocity
            rig.command(0.5)
            rig.sync()
            moved[at_sync] = (first, rig.device.plant.velocity)
    assert moved[False][0] > 0.0 and moved[False][1] > moved[False][0]
    assert moved[True][0] == 0.0 and moved[True][1] == pytest.approx(moved[False][0])


def test_disabled_until_enable_and_the_enabling_frame_applies_nothing(rig: Harness) -> None:
    assert rig.sync()[0] == AMP_DISABLED
    rig.command(0.5, enable=False)
    assert rig.sync() == (AMP_DISABLED, 0, 0.0)
    assert rig.device.counters.unsafe_commands == 1  # non-zero while disabled
    rig.command(0.5)
    assert rig.sync() == (AMP_ENABLED, 0, 0.0)  # enabled; nothing applied yet
    rig.command(0.5)
    assert rig.sync() == (AMP_ENABLED, 0, pytest.approx(0.5))
    rig.command(3.0)
    _, _, applied = rig.sync()
    assert applied == pytest.approx(1.0)  # saturated at the amplifier's limit
    rig.command(0.0, enable=False)
    assert rig.sync() == (AMP_DISABLED, 0, 0.0)


def test_command_watchdog_faults_and_only_a_reset_clears_it(rig: Harness) -> None:
    rig.command(0.0)
    rig.command(0.3)
    assert rig.sync()[0] == AMP_ENABLED
    for _ in range(12):  # no commands for 12 ms > 10 ms
        state = rig.sync()
    assert state == (AMP_FAULT, FAULT_COMMAND_TIMEOUT, 0.0)
    assert rig.device.counters.watchdog_trips == 1
    rig.command(0.3)  # an ordinary command does not clear a fault
    assert rig.sync()[0] == AMP_FAULT
    rig.command(0.0, enable=True, reset=True)  # reset only with Enable cleared
    assert rig.sync()[0] == AMP_FAULT
    rig.command(0.0, enable=False, reset=True)
    assert rig.sync() == (AMP_DISABLED, 0, 0.0)
    assert rig.device.counters.fault_resets == 1


def test_bad_stale_and_repeated_commands_are_rejected(rig: Harness) -> None:
    rig.command(0.0)
    rig.command(0.2)
    good = P.command.pack(rig.counter, 1, 0, 0.2)
    rig.command(0.9, counter=rig.counter)  # repeated counter
    rig.command(0.9, counter=(rig.counter - 5) & 0xFF)  # older
    rig.command(0.9, data=good[:-1])  # short
    rig.command(0.9, data=good[:-1] + bytes([good[-1] ^ 1]))  # bad checksum
    assert rig.sync()[2] == pytest.approx(0.2)
    assert rig.device.counters.stale_commands == 2
    assert rig.device.counters.bad_commands == 2
    rig.command(0.4, counter=(rig.counter + 3) & 0xFF)  # frames lost in between: accepted
    assert rig.sync()[2] == pytest.approx(0.4)


def test_differencing_encoder_measures_through_its_counts(tmp_path: Path) -> None:
    counts = 4096
    result = run(
        tmp_path,
        "duration_s=2",
        "reference.kind=constant",
        "reference.value=0.5",
        f"encoder.counts_per_rev={counts}",
        "sim.encoder.velocity=difference",
        "sim.friction.kind=none",
        "observer.kind=none",
    )
    assert result.stats.stop_reason == "completed"
    control = read_topic(tmp_path / "run.mcap", topics.CONTROL)
    velocity = np.array([c["velocity"] for c in control[10:]])
    step = 2 * math.pi / counts / 1e-3  # one count per period, in rad/s
    # every measurement is a whole number of counts per period
    assert np.allclose(velocity / step, np.round(velocity / step), atol=1e-3)
    assert abs(velocity.mean() - 0.5) < 0.01  # and they average to the true velocity
