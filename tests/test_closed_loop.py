"""The whole stack in lockstep over the simulated bus: the paper's result in miniature,
what the MCAP file holds, and bit-identical logs from identical runs."""

from __future__ import annotations

from pathlib import Path

import jsonschema
import orjson
import pytest

from rtctl.config import RunConfig
from rtctl.config.schema import from_mapping
from rtctl.protocol.codec import load_protocol
from rtctl.telemetry import topics
from rtctl.telemetry.mcap_format import iter_messages, iter_records, read_config, read_topic
from tests.conftest import run

SCHEMES = {
    "nofriction": ("observer.kind=none", "sim.friction.kind=none"),
    "friction": ("observer.kind=none", "sim.friction.kind=lugre"),
    "lugre": ("observer.kind=lugre", "sim.friction.kind=lugre"),
    "gms": ("observer.kind=gms", "sim.friction.kind=gms"),
}


@pytest.fixture(scope="module")
def paper_mse() -> dict[str, float]:
    # 40 s of seed 2 crosses zero velocity several times.
    return {
        name: run(None, "duration_s=40", "reference.seed=2", *sets).stats.mse
        for name, sets in SCHEMES.items()
    }


def test_friction_ruins_plain_pi(paper_mse: dict[str, float]) -> None:
    assert paper_mse["friction"] > 20 * paper_mse["nofriction"]


@pytest.mark.parametrize("observer", ["lugre", "gms"])
def test_observer_restores_the_friction_free_error(
    paper_mse: dict[str, float], observer: str
) -> None:
    assert paper_mse[observer] <= 1.05 * paper_mse["nofriction"]


def test_exact_observer_without_correction_lands_on_the_friction_free_row() -> None:
    free = run(None, "duration_s=20", *SCHEMES["nofriction"]).stats.mse
    exact = run(None, "duration_s=20", "observer.gain=0", *SCHEMES["lugre"]).stats.mse
    assert exact == pytest.approx(free, rel=0.05)


def test_pi_tracks_a_constant_reference_without_friction() -> None:
    result = run(
        None,
        "duration_s=5",
        "reference.kind=constant",
        "reference.value=0.5",
        *SCHEMES["nofriction"],
    )
    # Starting at the reference, the only error is from velocity quantisation (1e-5 rad/s).
    assert result.stats.max_abs_error < 1e-5


def test_srv02_plant_follows_a_sine_with_rig_gains(tmp_path: Path) -> None:
    result = run(
        tmp_path,
        "duration_s=5",
        "plant.kind=srv02",
        "observer.kind=none",
        "sim.friction.kind=none",
        "controller.kp=0.4",
        "controller.ki=40",
        "reference.kind=sine",
        "reference.amplitude=2",
        "reference.frequency_hz=0.2",
    )
    assert result.stats.stop_reason == "completed"
    control = read_topic(tmp_path / "run.mcap", topics.CONTROL)
    late = [abs(c["error"]) for c in control if c["t"] > 1.0]
    assert max(late) < 0.05 * 2.0


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, RunConfig, int]:
    tmp = tmp_path_factory.mktemp("mcap")
    # A scheduled change that leaves the run as it was, so every topic has messages.
    result = run(tmp, "duration_s=2", "schedule=[{t: 1.0, set: {safety.max_velocity: 40.0}}]")
    return tmp / "run.mcap", result.config, result.stats.cycles


def test_every_cycle_is_recorded(recorded: tuple[Path, RunConfig, int]) -> None:
    path, _, cycles = recorded
    control = read_topic(path, topics.CONTROL)
    timing = read_topic(path, topics.TIMING)
    plant = read_topic(path, topics.PLANT)
    assert len(control) == len(timing) == len(plant) == cycles == 2000
    assert [c["cycle"] for c in control] == list(range(cycles))
    assert control[1]["t"] == pytest.approx(1e-3)


def test_control_fields_are_consistent(recorded: tuple[Path, RunConfig, int]) -> None:
    path, _, _ = recorded
    for c in read_topic(path, topics.CONTROL):
        assert c["error"] == pytest.approx(c["reference"] - c["velocity"], abs=1e-15)
        assert c["u"] == pytest.approx(c["u_pi"] + c["u_comp"], abs=1e-12)


def test_plant_applies_the_command_sent(recorded: tuple[Path, RunConfig, int]) -> None:
    path, _, _ = recorded
    control = read_topic(path, topics.CONTROL)
    plant = read_topic(path, topics.PLANT)
    # plant row k reports the step driven by the command sent in cycle k−1 (zero-order hold)
    for k in range(1, len(plant), 97):
        assert plant[k]["command"] == pytest.approx(control[k - 1]["u"], abs=1e-6)
        assert control[k]["velocity"] == pytest.approx(plant[k]["velocity"], abs=5e-6)


def test_can_topic_carries_every_frame(recorded: tuple[Path, RunConfig, int]) -> None:
    path, config, cycles = recorded
    frames = read_topic(path, topics.CAN)
    by_id: dict[tuple[int, str], int] = {}
    for f in frames:
        by_id[(f["id"], f["dir"])] = by_id.get((f["id"], f["dir"]), 0) + 1
    p = load_protocol()
    assert by_id[(p.sync.frame_id, "tx")] == cycles
    assert by_id[(p.feedback.frame_id, "rx")] == cycles
    assert by_id[(p.status.frame_id, "rx")] == cycles
    # the commands, and the disabling one at the end
    assert by_id[(p.command.frame_id, "tx")] == cycles + 1
    # the device's heartbeat, one every period of the DBC's (the first at t = 0)
    run_s = cycles * config.period_s
    beats = by_id[(p.servo_heartbeat.frame_id, "rx")]
    assert beats == pytest.approx(run_s / p.heartbeat_period_s, abs=1)
    first_sync = next(f for f in frames if f["id"] == p.sync.frame_id)
    assert first_sync["data"] == "01"


def test_messages_match_their_schemas(recorded: tuple[Path, RunConfig, int]) -> None:
    """The JSON topics against their JSON schemas; the cycle topics, whose schemas are
    protobuf descriptors, each of its message's fields in order with its kind's type."""
    path, _, _ = recorded
    seen: set[str] = set()
    validators = {
        t: jsonschema.Draft202012Validator(orjson.loads(s)) for t, (_, s) in topics.SCHEMAS.items()
    }
    for i, (topic, _, message) in enumerate(iter_records(path)):
        if i % 50 == 0 or topic in (topics.EVENTS, topics.PARAMS):
            if topic in topics.MESSAGES:
                fields = topics.MESSAGES[topic].fields
                assert [(k, type(v)) for k, v in message.items()] == list(fields), topic
            else:
                validators[topic].validate(message)
            seen.add(topic)
    assert seen == set(topics.SCHEMAS) | set(topics.MESSAGES)


def test_metadata_holds_the_effective_config(recorded: tuple[Path, RunConfig, int]) -> None:
    path, config, _ = recorded
    assert from_mapping(RunConfig, read_config(path)) == config


def test_events_mark_start_and_stop(recorded: tuple[Path, RunConfig, int]) -> None:
    path, _, _ = recorded
    kinds = [e["kind"] for e in read_topic(path, topics.EVENTS)]
    assert kinds == ["start", "enabled", "params", "link", "stop"]


def test_same_seed_same_config_gives_bit_identical_logs(tmp_path: Path) -> None:
    """Everything the loop and the rig computed is identical; /timing holds wall-clock
    measurements by definition and is left out."""
    channel = "can.channel=determinism"
    run(
        tmp_path,
        "duration_s=1",
        "observer.kind=gms",
        "sim.friction.kind=gms",
        channel,
        name="a.mcap",
    )
    run(
        tmp_path,
        "duration_s=1",
        "observer.kind=gms",
        "sim.friction.kind=gms",
        channel,
        name="b.mcap",
    )
    deterministic = [topics.CONTROL, topics.PLANT, topics.CAN]
    a = [m[:3] for m in iter_messages(tmp_path / "a.mcap", deterministic)]
    b = [m[:3] for m in iter_messages(tmp_path / "b.mcap", deterministic)]
    assert len(a) > 6000
    assert sorted(a) == sorted(b)


def test_different_seeds_give_different_runs() -> None:
    one = run(None, "duration_s=1", "reference.seed=1").stats.sum_sq_error
    two = run(None, "duration_s=1", "reference.seed=2").stats.sum_sq_error
    assert one != two


def test_realtime_clock_runs_the_same_stack() -> None:
    # This machine is shared: a stall of the host must not fail the test, so every watchdog a
    # stall can trip is relaxed; timing figures come from `rtctl bench`, not from tests.
    result = run(
        None,
        "duration_s=0.5",
        "clock=realtime",
        "safety.max_lost_feedback=100000",
        "safety.heartbeat_timeout_s=1000",
        "sim.amplifier.command_timeout_s=10",
    )
    assert result.stats.stop_reason == "completed"
    assert result.stats.cycles + result.stats.skipped == 500
    assert result.link.feedback >= result.stats.cycles - result.stats.lost_feedback


def test_static_friction_in_closed_loop() -> None:
    free = run(None, "duration_s=20", "observer.kind=none", "sim.friction.kind=none")
    static = run(None, "duration_s=20", "observer.kind=none", "sim.friction.kind=stribeck")
    assert static.stats.stop_reason == "completed"
    assert static.stats.mse > 10 * free.stats.mse  # stiction at each reversal
