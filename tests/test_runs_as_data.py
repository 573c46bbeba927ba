"""Runs as data: `rtctl.read_run` and `rtctl export --signals` against what the recorder wrote
and what the run reported."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow.csv as pacsv
import pyarrow.parquet as pq
import pytest

import rtctl
from rtctl.telemetry import topics
from rtctl.telemetry.mcap_format import read_config, read_topic
from tests.conftest import run


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, float]:
    tmp = tmp_path_factory.mktemp("run")
    result = run(tmp, "duration_s=1.5", "schedule=[{t: 1.0, set: {controller.kp: 5.0}}]")
    return tmp / "run.mcap", result.stats.true_mse


def test_read_run_gives_every_topic_as_arrow(recorded: tuple[Path, float]) -> None:
    path, _ = recorded
    r = rtctl.read_run(path)
    assert r.config == read_config(path)
    assert {topics.CONTROL, topics.TIMING, topics.PLANT, topics.EVENTS, topics.PARAMS} <= set(
        r.topics
    )
    control = r[topics.CONTROL]
    assert control.to_pylist() == read_topic(path, topics.CONTROL)
    assert str(control.schema.field("cycle").type) == "int64"
    assert r[topics.PARAMS].to_pylist()[0]["new"] == 5.0
    with pytest.raises(KeyError, match="topics are"):
        r["/nothing"]


def test_signals_carry_the_truth_the_run_measured_itself_against(
    recorded: tuple[Path, float], tmp_path: Path
) -> None:
    path, true_mse = recorded
    signals = rtctl.read_run(path).signals()
    enabled = next(e["t"] for e in read_topic(path, topics.EVENTS) if e["kind"] == "enabled")
    t = signals["t"].to_numpy()
    error = signals["true_error"].to_numpy()[t >= enabled]
    assert float(np.mean(error**2)) == pytest.approx(true_mse, rel=1e-9)
    for suffix in ("parquet", "csv"):
        out = tmp_path / f"signals.{suffix}"
        cmd = [sys.executable, "-m", "rtctl", "export", str(path), "--signals", str(out)]
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
        assert done.returncode == 0 and f"wrote {signals.num_rows} cycles" in done.stdout
        back = pq.read_table(out) if suffix == "parquet" else pacsv.read_csv(out)
        assert back.num_rows == signals.num_rows
        assert np.allclose(back["true_error"].to_numpy(), signals["true_error"].to_numpy())
    bad = subprocess.run(
        [sys.executable, "-m", "rtctl", "export", str(path), "--signals", str(tmp_path / "x.txt")],
        capture_output=True,
        text=True,
    )
    assert bad.returncode == 2 and "expected a file ending .parquet or .csv" in bad.stderr
