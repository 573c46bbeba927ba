"""A sweep's results table on disk: `DIR/results.parquet`, one row a run, kept current as runs
finish without rewriting the whole file for every run.

Parquet cannot be appended to (a file is readable only once its footer is written), so the
table is replaced whole and atomically. Doing that for every finished run makes a sweep of n
runs write n²/2 rows: 2 ms a write at 64 rows, 28 ms at 5 000, which on a cluster finishing
dozens of runs a second would make the sweep's own process its bottleneck. So each finished
row is first appended to a journal beside the table (`results.parquet.journal`, one JSON line,
flushed: a SIGKILL loses none of it), and the table is replaced only when the time since the
last replacement is at least `WRITE_BUDGET` times what that one took — at most ~5 % of the
sweep's time, whatever the table's size — and at the end, when the journal is removed.

Readers without rtctl see the table, at most one write behind while a sweep runs;
`read_results` (and `--resume`) also take the journal's rows, so a killed sweep loses only the
runs in flight.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any, TextIO

import pyarrow as pa
import pyarrow.parquet as pq

from rtctl.errors import ConfigFileError

# The table is replaced when the time since the last replacement is this many times what that
# replacement took: the writes then cost at most 1 / (1 + WRITE_BUDGET) of the sweep's time.
WRITE_BUDGET = 20.0


def journal_path(table: Path) -> Path:
    return table.with_name(table.name + ".journal")


def read_results(table: Path) -> list[dict[str, Any]]:
    """Every row of a sweep's table, with the rows its journal holds that the table does not
    have yet (a sweep still running, or killed): one row a run id, the latest."""
    rows: dict[str, dict[str, Any]] = {}
    if table.exists():
        for row in pq.read_table(table).to_pylist():
            rows[row["run_id"]] = row
    for row in _journal_rows(journal_path(table)):
        rows[row["run_id"]] = row
    return list(rows.values())


def _journal_rows(path: Path) -> list[dict[str, Any]]:
    if not path.exists():
        return []
    rows = []
    for line in path.read_text().splitlines():
        try:
            row = json.loads(line)
        except json.JSONDecodeError:
            continue  # a line torn by a kill mid-write: its run was in flight
        if isinstance(row, dict) and "run_id" in row:
            rows.append(row)
    return rows


def _plain(value: object) -> object:
    """A numpy scalar as the Python number it holds (pyarrow takes both; JSON only the
    latter); anything else JSON cannot hold is a bug in the row, said as such."""
    item = getattr(value, "item", None)
    if callable(item) and type(value).__module__ == "numpy":
        return item()
    raise TypeError(f"results: a row value of type {type(value).__name__} has no JSON form")


def _as_table(rows: list[dict[str, Any]]) -> pa.Table:
    columns = sorted({k for r in rows for k in r})
    return pa.table({c: [r.get(c) for r in rows] for c in columns})


def write_table(path: Path, rows: list[dict[str, Any]]) -> None:
    tmp = path.with_suffix(".parquet.tmp")
    pq.write_table(_as_table(rows), tmp)
    os.replace(tmp, path)  # readers see the old table or the new one, never half of one


class ResultsTable:
    """The rows of one sweep's table: those found there (`resume`) and those added since."""

    def __init__(self, path: Path, resume: bool) -> None:
        self.path = path
        self.journal = journal_path(path)
        if not resume and (path.exists() or self.journal.exists()):
            # A journal alone is a table too: a sweep killed before its first write.
            raise ConfigFileError(f"sweep: {path} exists; pass --resume to add to it")
        self.rows: list[dict[str, Any]] = read_results(path) if resume else []
        self._dirty = False  # rows the table file does not hold as it stands
        self._next_write = 0.0  # monotonic time after which the table may be replaced
        if resume and self.journal.exists():
            self._replace()  # fold a killed sweep's journal into the table first
        self._journal: TextIO = self.journal.open("w")  # its rows are all in the table now

    def drop_failed(self) -> set[str]:
        """Forget the rows of runs that failed (a resumed sweep runs them again); the ids of
        the runs that finished, which it skips."""
        kept = [r for r in self.rows if r.get("status") == "ok"]
        self._dirty |= len(kept) != len(self.rows)
        self.rows = kept
        return {r["run_id"] for r in kept}

    def add(self, row: dict[str, Any]) -> None:
        line = json.dumps(row, default=_plain) + "\n"  # a row it cannot hold is not kept
        self.rows.append(row)
        self._dirty = True
        self._journal.write(line)
        self._journal.flush()
        if time.monotonic() >= self._next_write:
            self._replace()

    def close(self) -> None:
        """Replace the table with every row and remove the journal, whose rows it then holds."""
        self._journal.close()
        if self._dirty:
            self._replace()
        self.journal.unlink(missing_ok=True)

    def _replace(self) -> None:
        t0 = time.monotonic()
        write_table(self.path, self.rows)
        self._dirty = False
        done = time.monotonic()
        self._next_write = done + WRITE_BUDGET * (done - t0)
