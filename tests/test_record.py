"""The cycle record by name: the loop packs it by field name, the recorder writes each field
under its name, and both take their order from the one list, topics.CYCLE_RECORD."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from rtctl.config import ControllerConfig, SafetyConfig
from rtctl.core.clocks import LockstepClock
from rtctl.core.controllers import ControllerStage
from rtctl.core.loop import ControlLoop, LoopSinks
from rtctl.core.observers import Compensation
from rtctl.core.references import Constant
from rtctl.telemetry import topics
from rtctl.telemetry.mcap_format import read_topic
from rtctl.telemetry.recorder import Recorder
from tests.test_loop import EchoHardware, Rows


class FixedObserver:
    """Compensation of a value no other field has, so a swapped column shows."""

    estimate = 0.25

    def reset(self, velocity: float) -> None: ...

    def step(self, velocity: float, reference: float, dt: float) -> float:
        return self.estimate


def test_the_loop_packs_each_value_under_its_own_name() -> None:
    hw = EchoHardware(velocity=0.5)
    hw.measurement.position = 7.0
    rows = Rows()
    loop = ControlLoop(
        hw,
        ControllerStage(ControllerConfig(kp=2.0, ki=0.0, output_limit=100.0)),
        Compensation(FixedObserver()),
        Constant(1.5),
        LockstepClock(),
        0.01,
        sinks=LoopSinks(cycles=rows),
        safety=SafetyConfig(),
    )
    loop.run(3)
    assert len(rows.rows) == 3
    for k, row in enumerate(rows.rows):
        r = dict(zip(topics.CYCLE_FIELDS, row, strict=True))
        assert r["t"] == pytest.approx(0.01 * k) and r["cycle"] == k
        assert r["reference"] == 1.5 and r["velocity"] == 0.5 and r["error"] == 1.0
        assert r["u_pi"] == 2.0 and r["u_comp"] == 0.25 and r["u"] == 2.25
        assert r["position"] == 7.0 and r["status"] == 0
        assert r["wake_latency_us"] == 0.0  # lockstep wakes exactly on its deadline
        assert r["command_sent_us"] >= r["compute_us"] >= 0.0 and r["overrun"] == 0.0


def test_a_misnamed_field_cannot_be_packed() -> None:
    pushed: list[tuple[float, ...]] = []
    pack = topics.keyword_packer(topics.PLANT_RECORD, lambda *v: pushed.append(v))
    pack(t=1.0, velocity=2.0, friction=3.0, command=4.0, position=5.0)
    assert pushed == [(1.0, 2.0, 3.0, 4.0, 5.0)]
    with pytest.raises(TypeError):
        pack(t=1.0, velocity=2.0, friction=3.0, command=4.0, positon=5.0)
    with pytest.raises(TypeError):
        pack(1.0, 2.0, 3.0, 4.0, 5.0)  # keywords only: no order to get wrong


def _started_recorder(out: Path, nice: int = 0) -> Recorder:
    """A recorder of cycle rows only, with small rings, started."""
    rec = Recorder(
        out,
        {"config": "", "version": ""},
        cycle_capacity=16,
        can_capacity=16,
        with_plant=False,
        with_can=False,
        time_base_ns=0,
        nice=nice,
    )
    rec.start()
    return rec


def test_the_recorder_writes_each_field_under_its_name(tmp_path: Path) -> None:
    """A row whose every value is distinct, through the ring and the recorder process into
    MCAP: each topic's message holds each field's own value, with its JSON type."""
    values: dict[str, float] = {f.name: 10.0 + i for i, f in enumerate(topics.CYCLE_RECORD)}
    values["overrun"] = 1.0
    out = tmp_path / "record.mcap"
    rec = _started_recorder(out)
    topics.keyword_packer(topics.CYCLE_RECORD, rec.cycle.push)(**values)
    rec.close()
    expected = {
        f.name: f.kind(values[f.name]) if f.kind is not bool else values[f.name] != 0.0
        for f in topics.CYCLE_RECORD
    }
    for topic in (topics.CONTROL, topics.TIMING):
        (message,) = read_topic(out, topic)
        assert list(message) == list(topics.fields_of(topics.CYCLE_RECORD, topic))
        for name, value in message.items():
            assert value == expected[name] and type(value) is type(expected[name]), name


@pytest.mark.parametrize("nice", [0, 7])
def test_the_recorder_process_runs_at_its_configured_niceness(tmp_path: Path, nice: int) -> None:
    """`log.recorder_nice` above this process's own (the loop's): the recorder yields to the
    loop on a shared core."""
    rec = _started_recorder(tmp_path / "nice.mcap", nice=nice)
    try:
        pid = rec._process.pid
        assert pid is not None
        assert os.getpriority(os.PRIO_PROCESS, pid) == os.getpriority(os.PRIO_PROCESS, 0) + nice
    finally:
        rec.close()
    assert read_topic(tmp_path / "nice.mcap", topics.CONTROL) == []  # a finished file
