"""Recorded runs as data: `rtctl.read_run(PATH)` and the per-cycle signals table.

    run = rtctl.read_run("runs/rtctl-….mcap")
    run.config                 # the effective config, a dict
    run.topics                 # the topics the file holds
    run["/control"]            # any topic as an Arrow table
    run["/control"].to_pandas()  # for users of pandas (pandas installed)
    run.signals()              # one row a cycle: control, timing and the plant's truth

The numeric topics are read by rtctl's fast reader (their fields are known); the others
(events, settings changes, CAN frames) through their JSON.
"""

from __future__ import annotations

from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from rtctl.offline.analyze import plant_rows_at
from rtctl.telemetry import topics
from rtctl.telemetry.mcap_columns import json_objects, numeric_columns, read_topic_bytes
from rtctl.telemetry.mcap_format import TopicParts, read_config, read_metadata

NUMERIC = {
    topics.CONTROL: topics.CONTROL_FIELDS,
    topics.TIMING: topics.TIMING_FIELDS,
    topics.PLANT: topics.PLANT_FIELDS,
}
KNOWN = (*NUMERIC, topics.EVENTS, topics.PARAMS, topics.CAN)
KINDS = {f.name: f.kind for f in topics.CYCLE_RECORD}


class Run:
    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._raw = read_topic_bytes(self.path, KNOWN)
        self._tables: dict[str, pa.Table] = {}

    @cached_property
    def config(self) -> dict[str, Any]:
        return read_config(self.path)

    @cached_property
    def metadata(self) -> dict[str, dict[str, str]]:
        return read_metadata(self.path)

    @property
    def topics(self) -> list[str]:
        return [t for t in KNOWN if self._raw.get(t)]

    def __getitem__(self, topic: str) -> pa.Table:
        if topic not in KNOWN:
            raise KeyError(f"{topic!r}: this file's topics are {', '.join(self.topics)}")
        if topic not in self._tables:
            parts = self._raw.get(topic, TopicParts())
            if topic in NUMERIC:
                columns = numeric_columns(parts, NUMERIC[topic])
                for name, kind in KINDS.items():  # counters and flags as what they are
                    if name in columns and kind is not float:
                        columns[name] = np.asarray(columns[name]).astype(
                            np.int64 if kind is int else np.bool_
                        )
                self._tables[topic] = pa.table(columns)
            else:
                braces = topic in (topics.EVENTS, topics.PARAMS)
                rows = json_objects(parts, braces_in_strings=braces) if parts else []
                self._tables[topic] = pa.Table.from_pylist(rows)
        return self._tables[topic]

    def signals(self) -> pa.Table:
        """One row a cycle: the control record, its timing, and where the run was simulated
        the plant's true velocity, the true error and the true friction at that cycle."""
        control = self[topics.CONTROL]
        timing = self[topics.TIMING]
        table = control
        for name in timing.column_names:
            if name not in control.column_names:
                table = table.append_column(name, timing[name])
        plant = self[topics.PLANT]
        if plant.num_rows and table.num_rows:
            t = table["t"].to_numpy()
            rows = plant_rows_at(plant["t"].to_numpy(), t)
            truth = plant["velocity"].to_numpy()[rows]
            table = table.append_column("true_velocity", pa.array(truth))
            table = table.append_column(
                "true_error", pa.array(table["reference"].to_numpy() - truth)
            )
            table = table.append_column(
                "true_friction", pa.array(np.asarray(plant["friction"].to_numpy())[rows])
            )
        return table


def read_run(path: str | Path) -> Run:
    return Run(path)


def export_signals(mcap: Path, out: Path) -> int:
    """The per-cycle signals to OUT.parquet or OUT.csv; the rows written."""
    table = read_run(mcap).signals()
    out.parent.mkdir(parents=True, exist_ok=True)
    if out.suffix.lower() == ".parquet":
        import pyarrow.parquet as pq

        pq.write_table(table, out)
    else:
        import pyarrow.csv as pacsv

        pacsv.write_csv(table, out)
    return int(table.num_rows)
