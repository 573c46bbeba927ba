"""Settings changed while running: planning through the schema (all or nothing), the PI's
bumpless gain change, scheduled changes in lockstep, and live changes over the control socket
to a real-time run (order and atomicity; the timing figures are tools/bench_tuning.py's)."""

from __future__ import annotations

import json
import stat
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from rtctl.app.control import ControlError, find_socket
from rtctl.app.run import RunResult, execute
from rtctl.config import load_config
from rtctl.config.changes import plan
from rtctl.core.controllers import PIController
from rtctl.core.retuning import ChangeFeed
from rtctl.errors import ConfigError
from rtctl.telemetry import topics
from rtctl.telemetry.mcap_format import read_topic
from tests.conftest import config, run


@pytest.mark.parametrize(
    ("assignments", "message"),
    [
        ({"controller.kpp": 1.0}, "controller.kpp: unknown key (did you mean controller.kp?)"),
        ({"rate_hz": 500.0}, "rate_hz: expected a key tunable online"),
        ({"sim.plant.inertia": 1.0}, "sim.plant.inertia: expected a key tunable online"),
        ({"controller.kp": -1.0}, "controller.kp: expected a number >= 0, found -1.0"),
        ({"controller.kp": "fast"}, "controller.kp: expected a number >= 0"),
        ({"safety.max_velocity": 80.0}, "expected at most 50 (limits only tighten online)"),
        ({"controller.output_limit": 11.0}, "expected at most 10 (limits only tighten online)"),
        ({"observer.kind": "coulomb"}, "observer.kind: expected one of none | lugre | gms"),
        ({"observer.model.fc": 0.5}, "observer.model.fc: expected at most fs = 0.33"),
        ({"reference.amplitude": 0.1}, "reference.amplitude: expected a reference kind that"),
        ({}, "set: expected at least one KEY=VALUE"),
    ],
)
def test_a_refused_change_names_its_key_and_changes_nothing(
    assignments: dict[str, object], message: str
) -> None:
    base = config()
    feed = ChangeFeed(base)
    # a good key beside the bad one: the set is refused whole
    mixed = {"controller.ki": 20.0, **assignments}
    with pytest.raises(ConfigError) as caught:
        plan(base, mixed if assignments else {}, "tune")
    assert message in str(caught.value)
    assert "\n" not in str(caught.value)
    # through the feed, as the socket hands it over: answered, and nothing queued
    applied = feed.submit(mixed if assignments else {}, 0.0)
    feed.plan_inbox()
    assert applied.done.is_set() and applied.config_error
    assert applied.error == str(caught.value)
    assert feed.config is base and not feed.pending and not feed.inbox


def test_a_plan_holds_the_changes_and_the_config_they_leave() -> None:
    base = config("reference.kind=sine")
    changes = plan(
        base,
        {"controller.kp": 8, "reference.amplitude": 0.2, "safety.position_window": [-5, 5]},
        "tune",
    )
    assert [(c.key, c.old, c.new) for c in changes.changes] == [
        ("controller.kp", 4.0, 8.0),
        ("reference.amplitude", 0.05, 0.2),
        ("safety.position_window", None, [-5.0, 5.0]),
    ]
    after = changes.config
    assert after.controller.kp == 8.0 and after.reference.amplitude == 0.2
    assert after.safety.position_window == (-5.0, 5.0)
    assert after.encoder == base.encoder and after.sim == base.sim
    # tightening further is fine, widening the window is not
    plan(after, {"safety.position_window": [-4, 4]}, "tune")
    with pytest.raises(ConfigError, match="a window inside"):
        plan(after, {"safety.position_window": [-6, 4]}, "tune")


def test_a_pi_gain_change_is_bumpless() -> None:
    pi = PIController({"kp": 4.0, "ki": 16.0, "output_limit": 10.0})
    rng = np.random.default_rng(3)
    for e in rng.normal(0.0, 0.01, 50):
        pi.update(float(e), 0.0, 1e-3)
    before = pi.update(0.02, 0.0, 1e-3)  # the error 0.02, then the gains change
    pi.retune(kp=12.0, ki=40.0, output_limit=10.0)
    after = pi.update(0.02, 0.0, 1e-3)  # same error: the command continues
    # what remains is the one step of integration, ki·e·dt at the gain of the step before
    assert after - before == pytest.approx(16.0 * 0.02 * 1e-3, rel=1e-9)
    assert (pi.kp, pi.ki) == (12.0, 40.0)


def test_a_schedule_applies_at_the_first_cycle_at_or_after_its_time(tmp_path: Path) -> None:
    schedule = (
        "schedule=[{t: 1.0005, set: {observer.kind: none}},"
        " {t: 0.5, set: {controller.kp: 8.0, controller.ki: 32.0}}]"
    )
    result = run(tmp_path, "duration_s=1.5", schedule)
    assert result.stats.stop_reason == "completed"
    params = read_topic(tmp_path / "run.mcap", topics.PARAMS)
    assert [(p["cycle"], p["key"], p["old"], p["new"], p["source"]) for p in params] == [
        (500, "controller.kp", 4.0, 8.0, "schedule"),
        (500, "controller.ki", 16.0, 32.0, "schedule"),
        (1001, "observer.kind", "lugre", "none", "schedule"),
    ]
    assert all(p["received_t"] is None for p in params)
    control = read_topic(tmp_path / "run.mcap", topics.CONTROL)
    assert all(c["u_comp"] == 0.0 for c in control[1001:])
    assert any(c["u_comp"] != 0.0 for c in control[900:1001])
    events = [e for e in read_topic(tmp_path / "run.mcap", topics.EVENTS) if e["kind"] == "params"]
    assert (
        "controller.kp 4.0 -> 8.0, controller.ki 16.0 -> 32.0 (schedule, cycle 500)"
        in (events[0]["message"])
    )
    # lockstep: the same config, the same run, to the bit
    again = run(tmp_path, "duration_s=1.5", schedule, name="again.mcap")
    assert read_topic(tmp_path / "again.mcap", topics.CONTROL) == control
    assert again.stats.sum_sq_true_error == result.stats.sum_sq_true_error


def test_a_scheduled_change_keeps_a_live_one_made_before_it() -> None:
    base = config("schedule=[{t: 1.0, set: {observer.gain: 0.5}}]")
    feed = ChangeFeed(base)
    feed.submit({"controller.kp": 9.0}, 0.2)
    assert feed.due(0.25) == []  # received, not yet planned: the loop plans after a send
    feed.plan_inbox()
    first = feed.due(0.3)
    assert len(first) == 1 and feed.next_t == 1.0
    due = feed.due(1.0)
    assert len(due) == 1 and not isinstance(due[0], str)
    assert due[0].changes.config.controller.kp == 9.0
    assert due[0].changes.config.observer.gain == 0.5
    assert feed.next_t == float("inf")


def test_a_scheduled_limit_a_live_change_made_stricter_is_refused_then_not_applied() -> None:
    base = config("schedule=[{t: 1.0, set: {safety.max_velocity: 30.0}}]")
    feed = ChangeFeed(base)
    feed.submit({"safety.max_velocity": 20.0}, 0.1)
    feed.plan_inbox()
    feed.due(0.2)
    (reason,) = feed.due(1.0)
    assert isinstance(reason, str) and "at most 20" in reason
    assert feed.config.safety.max_velocity == 20.0


def _realtime_run(
    out: Path, control: Path, seconds: float
) -> tuple[threading.Thread, list[RunResult]]:
    cfg = load_config(
        None,
        [
            f"duration_s={seconds}",
            "clock=realtime",
            "log.can_frames=false",
            # What is tested is order and atomicity, not timing: a slow rate and lenient
            # feedback limits keep a noisy host from stopping the run early.
            "rate_hz=200",
            "can.feedback_timeout_s=0.002",
            "safety.max_lost_feedback=100000",
        ],
    )
    results: list[RunResult] = []
    thread = threading.Thread(target=lambda: results.append(execute(cfg, out, control=control)))
    thread.start()
    deadline = time.monotonic() + 30.0
    while not control.exists():
        assert time.monotonic() < deadline, "the run never opened its control socket"
        time.sleep(0.02)
    return thread, results


def test_live_changes_arrive_whole_and_in_order(tmp_path: Path) -> None:
    control = tmp_path / "c.sock"
    out = tmp_path / "live.mcap"
    thread, results = _realtime_run(out, control, 4.0)
    mode = control.stat().st_mode
    assert stat.S_ISSOCK(mode) and stat.S_IMODE(mode) == 0o600
    # The client is another process, as `rtctl tune` or a user's script would be: in this
    # one it would compete with the loop and the simulated rig for the interpreter.
    script = (
        "import json, sys\n"
        "from pathlib import Path\n"
        "from rtctl.app.control import ControlClient\n"
        "with ControlClient(Path(sys.argv[1])) as c:\n"
        "    out = [c.send({'controller.kp': 5.0, 'rate_hz': 10.0})]\n"
        "    for i in range(150):\n"
        "        out.append(c.send({'controller.kp': 4.0 + i / 100, 'controller.ki': 16.0 + i}))\n"
        "print(json.dumps(out))\n"
    )
    client = subprocess.run(
        [sys.executable, "-c", script, str(control)], capture_output=True, text=True, timeout=60
    )
    assert client.returncode == 0, client.stderr
    refused, *replies = json.loads(client.stdout)
    thread.join()
    assert refused["ok"] is False and refused["config"] and "rate_hz" in refused["error"]
    assert all(r["ok"] for r in replies)
    params = read_topic(out, topics.PARAMS)
    assert len(params) == 300
    # in order, a pair always in one cycle, the cycle each reply named, the olds chained
    for i in range(150):
        kp, ki = params[2 * i], params[2 * i + 1]
        assert (kp["key"], kp["new"]) == ("controller.kp", 4.0 + i / 100)
        assert (ki["key"], ki["new"]) == ("controller.ki", 16.0 + i)
        assert kp["cycle"] == ki["cycle"] == replies[i]["cycle"]
        assert kp["source"] == "tune" and kp["received_t"] == replies[i]["received_t"]
        if i:
            assert kp["old"] == 4.0 + (i - 1) / 100 and ki["old"] == 16.0 + i - 1
            assert kp["cycle"] >= params[2 * i - 2]["cycle"]
    assert [p["new"] for p in params[:2]] == [4.0, 16.0] and params[0]["old"] == 4.0
    assert results[0].stats.stop_reason == "completed"
    assert not control.exists()  # removed when the run ended


def test_tune_from_the_command_line(tmp_path: Path) -> None:
    control = tmp_path / "c.sock"
    thread, _ = _realtime_run(tmp_path / "cli.mcap", control, 3.0)

    def tune(*args: str) -> subprocess.CompletedProcess[str]:
        cmd = [sys.executable, "-m", "rtctl", "tune", "--control", str(control), *args]
        return subprocess.run(cmd, capture_output=True, text=True, timeout=60)

    good = tune("controller.kp=6", "observer.gain=0.3")
    bad = tune("controller.kp=7", "encoder.counts_per_rev=4096")
    thread.join()
    assert (
        good.returncode == 0
        and "applied controller.kp=6, observer.gain=0.3 at cycle" in good.stdout
    )
    assert bad.returncode == 2
    assert bad.stderr.strip().startswith("rtctl: tune: config: encoder.counts_per_rev: expected")
    params = read_topic(tmp_path / "cli.mcap", topics.PARAMS)
    assert [(p["key"], p["new"]) for p in params] == [
        ("controller.kp", 6.0),
        ("observer.gain", 0.3),
    ]
    gone = tune("controller.kp=8")
    assert gone.returncode == 1 and "cannot reach" in gone.stderr


def test_no_run_to_tune_is_one_line(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("XDG_RUNTIME_DIR", str(tmp_path))
    with pytest.raises(ControlError, match="no running rtctl run found"):
        find_socket(None)


def test_analyze_measures_the_segments_between_changes(tmp_path: Path) -> None:
    from rtctl.offline.analyze import analyze, format_segments

    run(tmp_path, "duration_s=2", "schedule=[{t: 1.0, set: {observer.kind: none}}]")
    path = tmp_path / "run.mcap"
    result = analyze(path)
    before, after = result["segments"]
    assert (before["set"], after["set"]) == ({}, {"observer.kind": "none"})
    control = read_topic(path, topics.CONTROL)
    enabled = next(e["t"] for e in read_topic(path, topics.EVENTS) if e["kind"] == "enabled")
    for segment, keep in (
        (before, lambda c: enabled <= c["t"] < 1.0),
        (after, lambda c: c["t"] >= 1.0),
    ):
        errors = np.array([c["error"] for c in control if keep(c)])
        assert segment["tracking"]["mse"] == pytest.approx(np.mean(errors**2), rel=1e-12)
        assert segment["tracking"]["samples"] == errors.size
    # without the observer the friction is uncompensated: the second half tracks worse
    assert after["true_tracking"]["mse"] > 10 * before["true_tracking"]["mse"]
    assert "observer.kind=none" in format_segments(result)
    windowed = analyze(path, 0.5, 1.5)["segments"]
    assert windowed[0]["from_s"] == pytest.approx(0.5) and windowed[1]["to_s"] == pytest.approx(1.5)
