"""tools/diagnose_tracking.py's verdicts: which value's truth restores a poor tracker, and
whether the observer check had named it."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))

from diagnose_tracking import format_row, summarise


def _row(ratio: float, swaps: dict[str, float], named: list[str]) -> dict[str, Any]:
    return {
        "index": 0,
        "kind": "lugre",
        "sensing": "4096 model",
        "ratio": ratio,
        "first_two": ratio,
        "per_seed": [ratio, ratio],
        "swaps": {n: {"error": 0.01, "ratio": r} for n, r in swaps.items()},
        "uncertain": [],
        "observer_named": named,
    }


def test_a_restoring_swap_is_counted_with_whether_the_observer_check_named_it() -> None:
    rows = [
        _row(3.0, {"vs": 0.9, "fs": 2.9}, ["vs"]),  # restored by vs, which the check named
        _row(2.0, {"fc": 1.0, "vs": 1.9}, ["vs"]),  # restored by fc, which it did not
        _row(2.5, {"fc": 2.4}, ["fc"]),  # restored by nothing
        _row(1.0, {}, []),
    ]
    text = summarise(rows)
    assert "brings 2 of the 3 beyond it within it" in text
    assert "the observer check having named that value on 1 of them" in text
    assert "vs +1.0 % → 0.90× (named by the observer check)" in format_row(rows[0])
