"""The results table: every finished row survives a kill (journal), the table's rewrites take
a bounded share of the time however long it grows, and a resume folds the journal in."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq
import pytest

from rtctl.app import results
from rtctl.app.results import ResultsTable, journal_path, read_results
from rtctl.app.sweep import plan, sweep
from rtctl.app.sweep_engines import LocalEngine
from rtctl.errors import ConfigFileError


def row(i: int) -> dict[str, Any]:
    return {"run_id": f"run{i:04d}", "status": "ok", "true_mse": 1e-7 * i + 1 / 3, "cycles": i}


class FakeClock:
    """Monotonic time that moves only when told: each table write takes `write_s`."""

    def __init__(self, write_s: float) -> None:
        self.t = 0.0
        self.write_s = write_s
        self.writes = 0

    def monotonic(self) -> float:
        return self.t


@pytest.fixture
def clock(monkeypatch: pytest.MonkeyPatch) -> FakeClock:
    fake = FakeClock(write_s=1.0)
    real_write = results.write_table

    def timed_write(path: Path, rows: list[dict[str, Any]]) -> None:
        real_write(path, rows)
        fake.writes += 1
        fake.t += fake.write_s

    monkeypatch.setattr(results.time, "monotonic", fake.monotonic)
    monkeypatch.setattr(results, "write_table", timed_write)
    return fake


def test_the_table_s_rewrites_take_a_bounded_share_of_the_time(
    tmp_path: Path, clock: FakeClock
) -> None:
    # A row every second and a write that takes one: rewriting for every row would spend
    # half the time writing; the budget spends 1 / (1 + WRITE_BUDGET) of it.
    table = ResultsTable(tmp_path / "results.parquet", resume=False)
    n = 420
    for i in range(n):
        table.add(row(i))
        clock.t += 1.0
    writes_while_running = clock.writes
    table.close()
    expected = n / (results.WRITE_BUDGET + 1)  # one write per 21 s of a 1 s-per-row sweep
    assert abs(writes_while_running - expected) <= 2
    assert clock.writes == writes_while_running + 1  # the last rows, at close
    rows = pq.read_table(tmp_path / "results.parquet").to_pylist()
    assert rows == [row(i) for i in range(n)]
    assert not journal_path(tmp_path / "results.parquet").exists()


def test_a_killed_sweep_s_rows_not_yet_in_the_table_are_in_its_journal(
    tmp_path: Path, clock: FakeClock
) -> None:
    path = tmp_path / "results.parquet"
    table = ResultsTable(path, resume=False)
    for i in range(5):
        table.add(row(i))  # the first is written at once; the next four wait for the budget
    # Killed here: no close. A half-written line (a kill mid-write) is what was in flight.
    with journal_path(path).open("a") as journal:
        journal.write('{"run_id": "run0005", "sta')
    assert [r["run_id"] for r in pq.read_table(path).to_pylist()] == ["run0000"]
    assert read_results(path) == [row(i) for i in range(5)]  # floats exact through the JSON

    resumed = ResultsTable(path, resume=True)  # folds the journal in before anything runs
    assert pq.read_table(path).to_pylist() == [row(i) for i in range(5)]
    assert journal_path(path).read_text() == ""
    resumed.add(row(5))
    resumed.close()
    assert read_results(path) == [row(i) for i in range(6)]


def test_a_newer_row_of_a_run_replaces_the_older_one(tmp_path: Path, clock: FakeClock) -> None:
    path = tmp_path / "results.parquet"
    table = ResultsTable(path, resume=False)
    table.add({**row(1), "status": "failed"})
    table.add(row(1))  # the retry on resume: in the journal, not yet in the table
    assert read_results(path) == [row(1)]


def test_a_sweep_without_resume_refuses_a_folder_with_only_a_journal(tmp_path: Path) -> None:
    """A sweep killed before its table was first written leaves a journal alone; a new sweep
    there would later read that sweep's rows as its own."""
    spec = tmp_path / "spec.yaml"
    spec.write_text("set: {duration_s: 0.2, log.can_frames: false}\nseeds: 1\n")
    out = tmp_path / "out"
    out.mkdir()
    journal_path(out / "results.parquet").write_text("")
    with pytest.raises(ConfigFileError, match="pass --resume"):
        sweep(plan(spec), out, LocalEngine(1), resume=False)
    outcome = sweep(plan(spec), out, LocalEngine(1), resume=True)
    assert outcome.ran == 1 and len(read_results(out / "results.parquet")) == 1
    assert not journal_path(out / "results.parquet").exists()


def test_a_resumed_sweep_runs_its_failed_runs_again_and_keeps_the_finished(
    tmp_path: Path,
) -> None:
    spec = tmp_path / "spec.yaml"
    spec.write_text("set: {duration_s: 0.2, log.can_frames: false}\nseeds: 2\n")
    runs = plan(spec)
    out = tmp_path / "out"
    out.mkdir()
    finished = {**row(0), "run_id": runs[0].run_id, "finished_at": 1.5}
    failed = {"run_id": runs[1].run_id, "status": "failed", "error": "worker died twice"}
    results.write_table(out / "results.parquet", [finished, failed])
    outcome = sweep(runs, out, LocalEngine(1), resume=True)
    assert outcome.ran == 1 and outcome.skipped == 1
    rows = {r["run_id"]: r for r in read_results(out / "results.parquet")}
    assert len(rows) == 2
    assert rows[runs[0].run_id]["finished_at"] == 1.5  # not run again
    assert rows[runs[1].run_id]["status"] == "ok" and rows[runs[1].run_id]["error"] is None


def test_numpy_scalars_in_a_row_reach_the_journal_as_the_numbers_they_hold(
    tmp_path: Path, clock: FakeClock
) -> None:
    path = tmp_path / "results.parquet"
    table = ResultsTable(path, resume=False)
    table.add(row(0))  # written to the table at once; the next one waits in the journal
    table.add({"run_id": "np", "cycles": np.int64(7), "true_mse": np.float64(1 / 3)})
    back = read_results(path)[1]
    assert back["cycles"] == 7 and type(back["cycles"]) is int
    assert back["true_mse"] == 1 / 3
    with pytest.raises(TypeError, match="type object has no JSON form"):
        table.add({"run_id": "bad", "cycles": object()})
    table.close()  # the refused row was not kept: the table still writes
    assert [r["run_id"] for r in read_results(path)] == ["run0000", "np"]
