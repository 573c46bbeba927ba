"""The in-memory cycle columns (rtctl.telemetry.cycle_columns) against the recording of the
same lockstep run: what a simulation reads from either is the same, bit for bit."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rtctl.app.run import execute
from rtctl.config import load_config
from rtctl.offline.identify_fit import read_columns
from rtctl.telemetry.cycle_columns import CycleColumns

NAMES = ("t", "reference", "u", "position", "status")


def test_a_run_s_columns_in_memory_are_its_recording_s_bit_for_bit(tmp_path: Path) -> None:
    config = load_config(None, ["duration_s=0.3", "reference.kind=sine"])
    execute(config, tmp_path / "run.mcap")
    recorded, _ = read_columns(tmp_path / "run.mcap")
    kept = CycleColumns(NAMES, config.cycles)
    execute(config, None, record=False, cycles=kept)
    columns = kept.columns()
    assert len(columns["t"]) == config.cycles
    for name in NAMES:
        np.testing.assert_array_equal(columns[name], recorded[name], err_msg=name)


def test_more_rows_than_allocated_are_kept_in_order() -> None:
    kept = CycleColumns(("cycle", "u"), 2)
    rows = [(0.001 * i, i, 0.0, 0.0, 0.0, 10.0 * i) for i in range(7)]
    for row in rows:
        kept.push(*row, *[0.0] * 9)
    np.testing.assert_array_equal(kept.columns()["cycle"], np.arange(7.0))
    np.testing.assert_array_equal(kept.columns()["u"], 10.0 * np.arange(7.0))


def test_a_name_the_cycle_record_does_not_have_is_refused() -> None:
    with pytest.raises(ValueError, match="not fields of the cycle record: torque"):
        CycleColumns(("t", "torque"), 10)
