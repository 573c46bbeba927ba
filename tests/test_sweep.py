"""`rtctl sweep`: a spec expanded and validated before anything runs, ids from the effective
config, one row a run with the run's own figures, and a killed sweep resumed to each run once."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from rtctl.app.cli import main
from rtctl.app.results import read_results
from rtctl.app.run import execute
from rtctl.app.sweep import plan, sweep
from rtctl.app.sweep_engines import METRICS, Engine, LocalEngine, make_engine
from rtctl.errors import ConfigError, ConfigFileError


def spec(tmp_path: Path, text: str, name: str = "spec.yaml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


GRID = """
set: {duration_s: 0.5, log.can_frames: false}
grid:
  observer.kind: [none, lugre]
zip:
  - {controller.kp: [4.0, 20.0], controller.ki: [16.0, 400.0]}
seeds: 2
"""


def test_a_spec_crosses_the_grid_zips_its_groups_and_repeats_each_seed(tmp_path: Path) -> None:
    runs = plan(spec(tmp_path, GRID))
    assert len(runs) == 2 * 2 * 2
    points = {
        (
            r.swept["observer.kind"],
            r.swept["controller.kp"],
            r.swept["controller.ki"],
            r.swept["reference.seed"],
        )
        for r in runs
    }
    assert ("lugre", 20.0, 400.0, 2) in points and ("none", 4.0, 16.0, 1) in points
    assert all((kp, ki) in ((4.0, 16.0), (20.0, 400.0)) for _, kp, ki, _ in points)
    assert len({r.run_id for r in runs}) == len(runs)
    for r in runs:
        assert r.config.duration_s == 0.5 and r.config.reference.seed == r.swept["reference.seed"]
    # a sweep that shares a run shares its id: the id is the effective config's
    other = plan(spec(tmp_path, GRID.replace("[none, lugre]", "[lugre]"), "other.yaml"))
    assert {r.run_id for r in other} < {r.run_id for r in runs}


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("grid: {controller.kpp: [1, 2]}\n", "controller.kpp: unknown key (did you mean"),
        ("grid: {controller.kp: [1, -2]}\n", "controller.kp: expected a number >= 0"),
        ("grids: {}\n", "sweep.grids: expected one of base, set, grid"),
        ("zip: [{controller.kp: [1, 2], controller.ki: [1]}]\n", "sweep.zip[0]: expected lists"),
        ("seeds: 0\n", "sweep.seeds: expected a count >= 1"),
    ],
)
def test_a_bad_spec_stops_before_anything_runs(tmp_path: Path, text: str, message: str) -> None:
    with pytest.raises(ConfigError, match=message.replace("(", r"\(").replace("[", r"\[")):
        plan(spec(tmp_path, text))


def test_each_row_holds_the_figures_its_run_gives_on_its_own(tmp_path: Path) -> None:
    runs = plan(spec(tmp_path, GRID.replace("seeds: 2", "seeds: 1")))
    outcome = sweep(runs, tmp_path / "out", LocalEngine(2), resume=False)
    assert outcome.ran == 4 and outcome.failed == 0
    table = pq.read_table(tmp_path / "out" / "results.parquet")
    rows = {r["run_id"]: r for r in table.to_pylist()}
    assert set(rows) == {r.run_id for r in runs}
    alone = execute(runs[3].config, None, record=False).stats  # lockstep: bit-identical
    row = rows[runs[3].run_id]
    assert row["true_mse"] == alone.true_mse and row["mse"] == alone.mse
    assert row["controller.kp"] == runs[3].swept["controller.kp"] and row["status"] == "ok"
    assert {"observer.kind", "reference.seed", "wall_s", "stop_reason"} <= set(table.column_names)


def test_a_killed_sweep_resumes_to_each_run_exactly_once(tmp_path: Path) -> None:
    path = spec(tmp_path, "set: {duration_s: 2.0, log.can_frames: false}\nseeds: 6\n", "kill.yaml")
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "rtctl", "sweep", str(path), "--out", str(out), "--jobs", "1"]
    proc = subprocess.Popen(
        cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True
    )
    table = out / "results.parquet"
    deadline = time.monotonic() + 120
    while not (table.exists() and len(read_results(table)) >= 2):
        assert time.monotonic() < deadline and proc.poll() is None
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)  # the sweep and its workers, mid-run
    proc.wait()
    before = {r["run_id"]: r["finished_at"] for r in read_results(table)}
    assert 2 <= len(before) < 6
    done = subprocess.run([*cmd, "--resume"], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    rows = read_results(table)
    ids = [r["run_id"] for r in rows]
    assert len(ids) == len(set(ids)) == 6  # each run exactly once
    for rid, finished in before.items():  # the ones done before the kill were not run again
        assert next(r for r in rows if r["run_id"] == rid)["finished_at"] == finished
    assert f"{6 - len(before)} run, {len(before)} already in the table" in done.stdout


# A controller that kills the worker process running it: always, or only the first time
# (a marker file remembers), to show a dead worker retried once and then recorded as failed.
DYING = """
import os
import time
from pathlib import Path


class Dies:
    def __init__(self, params):
        self.marker = Path(params["marker"]) if "marker" in params else None
        self.delay = float(params.get("delay", 0.0))

    def reset(self, velocity):
        pass

    def update(self, reference, velocity, dt):
        if self.marker is None:
            os._exit(3)
        if not self.marker.exists():
            time.sleep(self.delay)  # long enough for a neighbour to break a shared pool
            self.marker.write_text("died once")
            os._exit(3)
        return 4.0 * (reference - velocity)
"""


@pytest.fixture(scope="module")
def plugin_path(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    """`dying.py` importable here and in every worker (spawned or Ray's) started after."""
    folder = tmp_path_factory.mktemp("plugins")
    (folder / "dying.py").write_text(DYING)
    before = os.environ.get("PYTHONPATH")
    os.environ["PYTHONPATH"] = os.pathsep.join(filter(None, [str(folder), before]))
    sys.path.insert(0, str(folder))
    yield folder
    sys.path.remove(str(folder))
    if before is None:
        del os.environ["PYTHONPATH"]
    else:
        os.environ["PYTHONPATH"] = before


@pytest.fixture(scope="module")
def ray_cluster(plugin_path: Path) -> Iterator[None]:
    """One local Ray cluster for this module's Ray tests (the engine leaves a cluster it did
    not start running)."""
    import ray

    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()


def engine(name: str) -> Engine:
    return make_engine(name, 2, None)


@pytest.mark.parametrize("name", ["local", "ray"])
def test_a_dead_worker_is_retried_once_then_its_run_is_recorded_failed(
    tmp_path: Path, plugin_path: Path, ray_cluster: None, name: str
) -> None:
    marker = tmp_path / "marker"
    # A PI that completes; a controller whose first worker dies, after a delay in which its
    # neighbour, one that always kills its worker, has broken a shared pool and taken it down
    # too (not its own death: it must still get its retry); and that neighbour.
    text = f"""
set: {{duration_s: 0.3, log.can_frames: false}}
zip:
  - controller.kind: ["pi", "dying:Dies", "dying:Dies"]
    controller.params: [{{}}, {{marker: "{marker}", delay: 1.0}}, {{always: true}}]
"""
    runs = plan(spec(tmp_path, text))
    outcome = sweep(runs, tmp_path / "out", engine(name), resume=False)
    rows = {r["run_id"]: r for r in read_results(tmp_path / "out" / "results.parquet")}
    pi, once, always = (rows[r.run_id] for r in runs)
    assert pi["status"] == "ok" and pi["stop_reason"] == "completed"
    assert once["status"] == "ok", once["error"]  # the retry ran it
    assert once["stop_reason"] == "completed"
    assert marker.read_text() == "died once"
    assert always["status"] == "failed" and "worker died twice" in always["error"]
    assert outcome.failed == 1 and len(rows) == 3


def test_the_ray_engine_gives_the_local_engine_s_figures_bit_for_bit(
    tmp_path: Path, ray_cluster: None
) -> None:
    runs = plan(spec(tmp_path, GRID.replace("seeds: 2", "seeds: 1")))
    tables = {}
    for name in ("local", "ray"):
        sweep(runs, tmp_path / name, engine(name), resume=False)
        tables[name] = {r["run_id"]: r for r in read_results(tmp_path / name / "results.parquet")}
    assert set(tables["ray"]) == set(tables["local"]) == {r.run_id for r in runs}
    for rid, row in tables["ray"].items():
        for metric in METRICS:
            assert row[metric] == tables["local"][rid][metric], (rid, metric)


def test_an_address_where_nothing_listens_is_a_one_line_error_before_anything_is_written(
    tmp_path: Path,
) -> None:
    with socket.socket() as probe:  # a port that was free a moment ago: nothing listens
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    path = spec(tmp_path, "set: {duration_s: 0.3}\nseeds: 1\n")
    for address in (f"127.0.0.1:{port}", f"ray://127.0.0.1:{port}"):
        with pytest.raises(ConfigFileError, match=f"--address {address}: nothing answers"):
            make_engine("ray", 2, address)
        out = tmp_path / "out"
        code = main(
            ["sweep", str(path), "--out", str(out), "--engine", "ray", "--address", address]
        )
        assert code == 2 and not out.exists()
    with pytest.raises(ConfigFileError, match="expected auto, HOST:PORT or ray://HOST:PORT"):
        make_engine("ray", 2, "headnode")


@pytest.mark.parametrize(
    "address",
    [
        "headnode",
        "host:",
        ":6379",
        "host:abc",
        "host:-1",
        "host:0",
        "host:65536",
        "ray://",
        "ray://host",
    ],
)
def test_a_malformed_address_is_a_one_line_error_naming_the_forms_it_takes(
    tmp_path: Path, address: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(ConfigFileError, match="expected auto, HOST:PORT or ray://HOST:PORT"):
        make_engine("ray", 2, address)
    path = spec(tmp_path, "set: {duration_s: 0.3}\nseeds: 1\n")
    out = tmp_path / "out"
    code = main(["sweep", str(path), "--out", str(out), "--engine", "ray", "--address", address])
    err = capsys.readouterr().err.strip()
    assert code == 2 and not out.exists()
    assert len(err.splitlines()) == 1 and repr(address) in err


def test_rtctl_sweep_joins_a_running_ray_cluster_with_address_auto(tmp_path: Path) -> None:
    """`ray start --head` as a user would, then the CLI with `--engine ray --address auto`:
    the rows come from the cluster, and the sweep leaves the cluster running."""
    ray_cli = Path(sys.executable).with_name("ray")
    env = {**os.environ, "RAY_ADDRESS": ""}
    started = subprocess.run(
        [str(ray_cli), "start", "--head", "--num-cpus", "2", "--include-dashboard", "false"],
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
    )
    assert started.returncode == 0, started.stderr
    try:
        path = spec(tmp_path, "set: {duration_s: 0.3, log.can_frames: false}\nseeds: 3\n")
        out = tmp_path / "out"
        cmd = [sys.executable, "-m", "rtctl", "sweep", str(path), "--out", str(out)]
        done = subprocess.run(
            [*cmd, "--engine", "ray", "--address", "auto"],
            capture_output=True,
            text=True,
            timeout=300,
            env=env,
        )
        assert done.returncode == 0, done.stderr
        assert "on 2 ray worker(s) at auto" in done.stdout
        rows = read_results(out / "results.parquet")
        assert len(rows) == 3 and all(r["status"] == "ok" for r in rows)
        # Without --address the sweep starts a cluster of its own beside the running one
        # (a bare ray.init() would join that one and refuse num_cpus), and stops only its own.
        own = subprocess.run(
            [*cmd[:-1], str(tmp_path / "own"), "--engine", "ray", "--jobs", "1"],
            capture_output=True,
            text=True,
            timeout=300,
            env=env,
        )
        assert own.returncode == 0, own.stderr
        assert len(read_results(tmp_path / "own" / "results.parquet")) == 3
        status = subprocess.run(
            [str(ray_cli), "status"], capture_output=True, text=True, timeout=60, env=env
        )
        assert status.returncode == 0  # still up: the sweep did not stop a cluster it joined
    finally:
        subprocess.run([str(ray_cli), "stop", "--force"], capture_output=True, timeout=120)
