"""Controllers are plugins: a user's class named in the config runs through the same loop, and
a bad one is refused before anything moves or stops the run safely, in one line."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from rtctl.telemetry.mcap_format import read_topic

PLUGINS = '''
class P2:
    """u = gain * (reference - velocity)."""

    def __init__(self, params):
        self.gain = float(params["gain"])

    def reset(self, velocity):
        pass

    def update(self, reference, velocity, dt):
        return self.gain * (reference - velocity)


class NoUpdate:
    def __init__(self, params): ...
    def reset(self, velocity): ...


class Picky:
    def __init__(self, params):
        raise ValueError("needs a gain")
    def reset(self, velocity): ...
    def update(self, reference, velocity, dt): ...


class Boom(P2):
    def update(self, reference, velocity, dt):
        self.calls = getattr(self, "calls", 0) + 1
        if self.calls == 50:
            return 1.0 / 0.0
        return 0.0


class Nan(P2):
    def update(self, reference, velocity, dt):
        return float("nan")
'''


def rtctl(cwd: Path, *args: str) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": str(cwd)}
    return subprocess.run(
        [sys.executable, "-m", "rtctl", *args], cwd=cwd, capture_output=True, text=True, env=env
    )


@pytest.fixture
def plugin_dir(tmp_path: Path) -> Path:
    (tmp_path / "mymod.py").write_text(PLUGINS)
    return tmp_path


def test_a_users_controller_runs_and_logs_its_command_as_u_pi(plugin_dir: Path) -> None:
    proc = rtctl(
        plugin_dir,
        "run",
        "--duration",
        "2",
        "--out",
        "p2.mcap",
        "--set",
        "controller.kind=mymod:P2",
        "--set",
        "controller.params.gain=3",
    )
    assert proc.returncode == 0, proc.stderr
    control = read_topic(plugin_dir / "p2.mcap", "/control")
    enabled = [r for r in control if r["status"] == 0 and r["u"] != 0.0]
    assert len(enabled) > 0.99 * len(control)  # all but the enabling handshake's cycles
    for r in enabled:
        assert r["u_pi"] == 3.0 * (r["reference"] - r["velocity"]) == 3.0 * r["error"]
        assert r["u"] == pytest.approx(r["u_pi"] + r["u_comp"], abs=1e-15)


@pytest.mark.parametrize(
    ("settings", "message"),
    [
        (
            ["controller.kind=nomod:P2"],
            "rtctl: config: controller.kind: expected pi or an importable "
            "'package.module:ClassName', found 'nomod:P2' (ModuleNotFoundError: No module named "
            "'nomod')",
        ),
        (
            ["controller.kind=mymod:P3"],
            "rtctl: config: controller.kind: expected pi or an importable "
            "'package.module:ClassName', found 'mymod:P3' (no class P3)",
        ),
        (
            ["controller.kind=mymod:NoUpdate"],
            "rtctl: config: controller.kind: expected a class with reset(velocity) and "
            "update(reference, velocity, dt), found 'mymod:NoUpdate' (no method update)",
        ),
        (
            ["controller.kind=mymod:Picky"],
            "rtctl: config: controller.params: expected parameters that mymod:Picky accepts, "
            "found {} (ValueError: needs a gain)",
        ),
        (
            ["controller.kind=mymod:P2"],
            "rtctl: config: controller.params: expected parameters that mymod:P2 accepts, "
            "found {} (KeyError: 'gain')",
        ),
        (
            ["controller.kind=lqr"],
            "rtctl: config: controller.kind: expected pi or 'package.module:ClassName', "
            "found 'lqr'",
        ),
        (
            ["controller.params.gain=3"],
            "rtctl: config: controller.params: expected nothing for kind pi (its gains are "
            "controller.kp and controller.ki), found {'gain': 3}",
        ),
        (
            ["controller.params=5"],
            "rtctl: config: controller.params: expected a mapping of names to values, found 5",
        ),
    ],
)
def test_a_bad_controller_is_refused_before_anything_moves(
    plugin_dir: Path, settings: list[str], message: str
) -> None:
    args = [a for s in settings for a in ("--set", s)]
    proc = rtctl(plugin_dir, "run", "--duration", "1", "--out", "never.mcap", *args)
    assert proc.returncode == 2
    assert proc.stderr.splitlines() == [message]
    assert not (plugin_dir / "never.mcap").exists()


@pytest.mark.parametrize(
    ("kind", "reason"),
    [
        ("mymod:Boom", "controller mymod:Boom raised ZeroDivisionError: float division by zero"),
        ("mymod:Nan", "controller mymod:Nan returned nan"),
    ],
)
def test_a_controller_that_fails_mid_run_is_a_safe_stop(
    plugin_dir: Path, kind: str, reason: str
) -> None:
    proc = rtctl(
        plugin_dir,
        "run",
        "--duration",
        "1",
        "--out",
        "fail.mcap",
        "--set",
        f"controller.kind={kind}",
        "--set",
        "controller.params.gain=1",
    )
    assert proc.returncode == 1
    assert proc.stderr.splitlines() == [f"rtctl: safe stop: {reason}"]
    events = read_topic(plugin_dir / "fail.mcap", "/events")
    assert any(e["kind"] == "safe_stop" and e["message"] == reason for e in events)
