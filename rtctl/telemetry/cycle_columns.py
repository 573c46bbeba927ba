"""A run's cycle columns kept in memory: a RowSink for `run.execute(..., record=False,
cycles=...)`, for callers that simulate many short runs and read a column or two of each.

Why not the recording: a recorded run starts the recorder's process, encodes every topic to
MCAP and is read back; for the identified rig simulated under a sliding sine that was about
0.1 s of each 0.25 s simulation (cProfile, the heavy test's rig).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from rtctl.telemetry.topics import CYCLE_FIELDS


class CycleColumns:
    """The named fields of each cycle's row (topics.CYCLE_RECORD), in arrays allocated for
    `rows` rows up front (grown by doubling should a run push more)."""

    def __init__(self, names: tuple[str, ...], rows: int) -> None:
        unknown = [n for n in names if n not in CYCLE_FIELDS]
        if unknown:
            raise ValueError(f"not fields of the cycle record: {', '.join(unknown)}")
        self.names = names
        self._index = tuple(CYCLE_FIELDS.index(n) for n in names)
        self._data = np.empty((len(names), max(rows, 1)))
        self._rows = 0

    def push(self, *values: Any) -> None:
        row = self._rows
        if row == self._data.shape[1]:
            self._data = np.concatenate([self._data, np.empty_like(self._data)], axis=1)
        data = self._data
        for column, field in enumerate(self._index):
            data[column, row] = values[field]
        self._rows = row + 1

    def columns(self) -> dict[str, np.ndarray]:
        """Each name's column over the rows pushed (views: copy to keep past another push)."""
        return {n: self._data[i, : self._rows] for i, n in enumerate(self.names)}
