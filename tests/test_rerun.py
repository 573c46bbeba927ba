"""Rerun: the live stream from the recorder, replay from MCAP through the same code, and the
real viewer, headless, showing the plots."""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from rtctl.config.rerun_mode import (
    Connect,
    Off,
    Save,
    Serve,
    Spawn,
    mode_text,
    parse_rerun_mode,
)
from rtctl.telemetry.rerun_stream import replay
from tests.conftest import run

DATA = Path(__file__).parent / "data"
GOLDEN = DATA / "golden-sine-pi-friction.mcap"
RERUN = Path(sys.executable).with_name("rerun")
ENTITIES = {
    "/velocity/reference",
    "/velocity/measured",
    "/velocity/true",
    "/error",
    "/friction/true",
    "/friction/estimated",
    "/command/u",
    "/command/u_pi",
    "/timing/wake_latency_us",
    "/timing/compute_us",
    "/timing/overrun",
    "/can/frames_per_s",
    "/events",
}


def entities(rrd: Path) -> set[str]:
    out = subprocess.run(
        [str(RERUN), "rrd", "stats", str(rrd)], capture_output=True, text=True, check=True
    ).stdout
    block = out.split("Num chunks per entity")[1].split("Num chunks per index")[0]
    return {line.split(":")[0] for line in block.splitlines() if line.startswith("/")}


def test_modes() -> None:
    assert parse_rerun_mode("off") == Off()
    assert parse_rerun_mode("spawn") == Spawn()
    assert parse_rerun_mode("connect") == Connect("rerun+http://127.0.0.1:9876/proxy")
    url = "rerun+http://127.0.0.1:9999/proxy"
    assert parse_rerun_mode(f"connect:{url}") == Connect(url)
    assert parse_rerun_mode("save:x.rrd") == Save("x.rrd")
    assert parse_rerun_mode("serve") == Serve(9876) and parse_rerun_mode("serve:9000") == Serve(
        9000
    )
    # A port, a near-miss spelling or a bare word never falls through to writing a file.
    for bad in ("save", "spawn:1", "serve:0.0.0.0", "serve:99999", "bogus", "9876", "sav:x"):
        with pytest.raises(ValueError):
            parse_rerun_mode(bad)


@pytest.mark.parametrize(
    "text", ["off", "spawn", "connect:rerun+http://h:1/proxy", "save:a.rrd", "serve:7"]
)
def test_mode_text_round_trips(text: str) -> None:
    assert mode_text(parse_rerun_mode(text)) == text


def test_bad_mode_stops_before_the_run(tmp_path: Path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "rtctl", "run", "--rerun", "sav:x"],
        capture_output=True,
        text=True,
        cwd=tmp_path,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip() == (
        "rtctl: run: argument --rerun: expected off | spawn | connect[:URL] | save:PATH.rrd | "
        "serve[:PORT], found 'sav:x'"
    )


def test_live_run_streams_every_view(tmp_path: Path) -> None:
    rrd = tmp_path / "live.rrd"
    result = run(tmp_path, "duration_s=2", f"log.rerun=save:{rrd}")
    assert result.recorder is not None and result.recorder.rerun_dropped == 0
    assert entities(rrd) >= ENTITIES
    assert result.stats.cycles == 2000  # the MCAP side is untouched by streaming


def test_replay_shows_the_same_views_as_live(tmp_path: Path) -> None:
    rrd = tmp_path / "replay.rrd"
    counts = replay(GOLDEN, Save(str(rrd)))
    assert counts == {"cycles": 2500, "events": 4}
    assert entities(rrd) >= ENTITIES


def test_replay_of_a_truncated_file(tmp_path: Path) -> None:
    cut = tmp_path / "cut.mcap"
    data = GOLDEN.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    counts = replay(cut, Save(str(tmp_path / "cut.rrd")))
    assert 0 < counts["cycles"] < 2500


def test_an_absent_viewer_does_not_hold_up_the_run(tmp_path: Path) -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # nothing listens here
    result = run(tmp_path, "duration_s=2", f"log.rerun=connect:rerun+http://127.0.0.1:{port}/proxy")
    assert result.stats.stop_reason == "completed" and result.stats.cycles == 2000
    assert result.recorder is not None and sum(result.recorder.messages.values()) > 10000


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


HEADLESS = shutil.which("Xvfb") is not None and any(
    Path("/usr/share/vulkan/icd.d").glob("lvp_icd*.json")
)


@pytest.mark.skipif(not HEADLESS, reason="needs Xvfb and mesa-vulkan-drivers (lavapipe)")
def test_viewer_shows_the_plots_headless(tmp_path: Path) -> None:
    import rerun as rr
    import rerun.experimental as rx
    from matplotlib import image

    display = f":{_free_port() % 1000 + 100}"
    port = _free_port()
    xvfb = subprocess.Popen(
        ["Xvfb", display, "-screen", "0", "1600x1000x24"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    env = {
        **os.environ,
        "DISPLAY": display,
        "WGPU_BACKEND": "vulkan",
        "XDG_RUNTIME_DIR": str(tmp_path),
    }
    viewer = subprocess.Popen(
        [str(RERUN), "--port", str(port), "--hide-welcome-screen"],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        url = f"rerun+http://127.0.0.1:{port}/proxy"
        deadline = time.monotonic() + 60
        while True:
            try:
                with socket.create_connection(("127.0.0.1", port), timeout=1):
                    break
            except OSError:
                assert time.monotonic() < deadline, "the viewer did not start"
                time.sleep(0.5)
        replay(GOLDEN, Connect(url))
        time.sleep(3)
        # rerun.Viewer where the SDK has it (0.46 on); ViewerClient, its older name, before.
        client = rr.Viewer(url) if hasattr(rr, "Viewer") else rx.ViewerClient(url)
        png = client.take_screenshot()
        shot = tmp_path / "viewer.png"
        shot.write_bytes(png)
        pixels = image.imread(shot)[..., :3]
        assert pixels.shape[0] > 500 and pixels.shape[1] > 800
        # plotted lines: many distinct colours, not a blank or a single-colour frame
        colours = np.unique((pixels * 255).astype(np.uint8).reshape(-1, 3), axis=0)
        assert len(colours) > 200
        assert pixels.std() > 0.05
    finally:
        viewer.terminate()
        xvfb.terminate()
        viewer.wait(timeout=10)
        xvfb.wait(timeout=10)


def _listening_addresses(port: int) -> set[str]:
    """Local addresses with a socket listening on `port` (from /proc/net/tcp and tcp6)."""
    found = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for line in Path(table).read_text().splitlines()[1:]:
            local, _remote, state = line.split()[1:4]
            address, hex_port = local.split(":")
            if int(hex_port, 16) == port and state == "0A":  # LISTEN
                found.add(address)
    return found


def test_serve_binds_loopback_only(tmp_path: Path) -> None:
    port = _free_port()
    result = run(tmp_path, "duration_s=1", f"log.rerun=serve:{port}")
    server = result.rerun_server
    try:
        assert result.rerun_url == f"rerun+http://127.0.0.1:{port}/proxy"
        assert result.stats.stop_reason == "completed"
        assert _listening_addresses(port) == {"0100007F"}  # 127.0.0.1, nothing else
    finally:
        if server is not None:
            # its whole session: the `rerun` script runs the server binary as a child, which
            # killing the script alone leaves running
            os.killpg(server.pid, signal.SIGKILL)  # type: ignore[attr-defined]
            server.wait()  # type: ignore[attr-defined]


def test_replay_command_line(tmp_path: Path) -> None:
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "rtctl",
            "replay",
            str(GOLDEN),
            "--rerun",
            f"save:{tmp_path / 'r.rrd'}",
        ],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("replayed 2500 cycles and 4 events")
    assert (tmp_path / "r.rrd").stat().st_size > 100_000
    bad = subprocess.run(
        [sys.executable, "-m", "rtctl", "replay", str(GOLDEN), "--rerun", "nope"],
        capture_output=True,
        text=True,
    )
    assert bad.returncode == 2
    assert bad.stderr == (
        "rtctl: replay: argument --rerun: expected off | spawn | connect[:URL] | "
        "save:PATH.rrd | serve[:PORT], found 'nope'\n"
    )
